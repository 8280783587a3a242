//! Which evaluated weights a run hands over (`learner.select`).
//!
//! Every validation evaluation is 240 legs, so on a flat curve the best of some fifty
//! of them is mostly the luckiest. `mean-of-3` scores an evaluation by its success
//! averaged with the evaluations before and after it, and keeps the middle one's
//! weights: the choice lags one evaluation, and the last one is never kept.
//! `scripts/selection.py` replays the rules on finished runs' `eval.csv`.

use anyhow::Context;
use navrl_policy::{Bundle, Policy};
use navrl_sim::Summary;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::Path;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Select {
    /// The evaluation with the highest success, then return; the first of equals.
    #[default]
    Best,
    /// The evaluation whose success, averaged with its two neighbours', is highest;
    /// then its own return.
    #[serde(rename = "mean-of-3")]
    MeanOf3,
}

/// What a rule ranks by: success rate, then mean return.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    pub success: f32,
    pub ret: f32,
}

impl Score {
    fn of(s: &Summary) -> Score {
        Score { success: s.success_rate, ret: s.episode_return.mean }
    }
    fn above(self, o: Score) -> bool {
        (self.success, self.ret) > (o.success, o.ret)
    }
}

/// One validation evaluation's weights.
#[derive(Clone)]
pub struct Evaluated {
    pub version: u64,
    pub updates: u64,
    pub env_steps: u64,
    pub bundle: Bundle,
    pub policy: Policy,
}

/// The rule and the evaluations it still needs, each with what it kept of them (the
/// learner's [`Evaluated`]). Not checkpointed: a resumed run refills the window from
/// its next evaluations.
pub struct Selector<T> {
    rule: Select,
    window: VecDeque<(Summary, T)>,
}

impl<T> Selector<T> {
    pub fn new(rule: Select) -> Selector<T> {
        Selector { rule, window: VecDeque::with_capacity(3) }
    }

    /// Takes the next validation evaluation; gives the one the rule proposes now, with
    /// its score (none while `mean-of-3` has fewer than three evaluations).
    pub fn offer(&mut self, val: Summary, item: T) -> Option<(Score, &Summary, &T)> {
        let keep = match self.rule {
            Select::Best => 1,
            Select::MeanOf3 => 3,
        };
        if self.window.len() == keep {
            self.window.pop_front();
        }
        self.window.push_back((val, item));
        if self.window.len() < keep {
            return None;
        }
        let success = self.window.iter().map(|(s, _)| s.success_rate).sum::<f32>() / keep as f32;
        let (val, item) = &self.window[keep / 2];
        Some((Score { success, ret: val.episode_return.mean }, val, item))
    }
}

/// The weights kept so far, with the score that chose them.
#[derive(Clone, Debug)]
pub struct BestPolicy {
    /// The kept evaluation's own validation figures.
    pub val: Summary,
    pub score: Score,
    pub version: u64,
    pub updates: u64,
    pub env_steps: u64,
    pub bundle: Bundle,
}

impl BestPolicy {
    pub fn new(val: &Summary, e: &Evaluated, score: Score) -> BestPolicy {
        BestPolicy { val: val.clone(), score, version: e.version, updates: e.updates, env_steps: e.env_steps, bundle: e.bundle.clone() }
    }

    pub fn beats(&self, s: Score) -> bool {
        s.above(self.score)
    }

    /// The file form: the policy, with its validation figures, score and counters in
    /// metadata.
    pub fn to_bundle(&self) -> Bundle {
        let mut b = self.bundle.clone();
        b.meta.insert("navrl.best.val".into(), serde_json::to_string(&self.val).expect("summaries serialise"));
        b.meta.insert("navrl.best.at".into(), format!("{} {} {}", self.version, self.updates, self.env_steps));
        b.meta.insert("navrl.best.score".into(), format!("{} {}", self.score.success, self.score.ret));
        b.seal();
        b
    }

    /// Reads `best_policy.safetensors` back (None when absent or without its figures).
    /// A file written before `navrl.best.score` was scored by its own figures.
    pub fn load(path: &Path) -> anyhow::Result<Option<BestPolicy>> {
        if !path.exists() {
            return Ok(None);
        }
        let b = navrl_policy::weights::read_file(path)?;
        let (Some(val), Some(at)) = (b.meta.get("navrl.best.val"), b.meta.get("navrl.best.at")) else { return Ok(None) };
        let val: Summary = serde_json::from_str(val).with_context(|| format!("{}: navrl.best.val", path.display()))?;
        let n: Vec<u64> = at.split(' ').filter_map(|x| x.parse().ok()).collect();
        anyhow::ensure!(n.len() == 3, "{}: navrl.best.at `{at}` is not `version updates env_steps`", path.display());
        let score = match b.meta.get("navrl.best.score") {
            None => Score::of(&val),
            Some(s) => {
                let f: Vec<f32> = s.split(' ').filter_map(|x| x.parse().ok()).filter(|x: &f32| x.is_finite()).collect();
                anyhow::ensure!(f.len() == 2, "{}: navrl.best.score `{s}` is not `success return`", path.display());
                Score { success: f[0], ret: f[1] }
            }
        };
        Ok(Some(BestPolicy { val, score, version: n[0], updates: n[1], env_steps: n[2], bundle: b }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The index a rule keeps over a run's validation successes, as the learner keeps it.
    fn kept(rule: Select, successes: &[f32]) -> Option<usize> {
        let mut sel = Selector::new(rule);
        let mut best: Option<(Score, usize)> = None;
        for (i, &s) in successes.iter().enumerate() {
            let val = Summary { success_rate: s, ..Summary::default() };
            if let Some((score, _, &j)) = sel.offer(val, i) {
                if best.is_none_or(|(b, _)| score.above(b)) {
                    best = Some((score, j));
                }
            }
        }
        best.map(|(_, j)| j)
    }

    #[test]
    fn the_rules_are_spelt_as_the_docs_give_them() {
        assert_eq!(serde_json::from_str::<Select>("\"mean-of-3\"").unwrap(), Select::MeanOf3);
        assert_eq!(serde_json::from_str::<Select>("\"best\"").unwrap(), Select::Best);
    }

    #[test]
    fn best_keeps_the_highest_evaluation_and_the_first_of_equals() {
        assert_eq!(kept(Select::Best, &[0.9, 0.97, 0.8, 0.9, 0.97, 0.93]), Some(1));
    }

    #[test]
    fn mean_of_3_keeps_the_middle_of_the_best_three_and_never_an_end() {
        // One lucky 0.97 among poor neighbours loses to a steady stretch: 0.92 between
        // 0.93 and 0.95 is kept, and neither the 0.97 nor the last evaluation is.
        let run = [0.9, 0.97, 0.8, 0.9, 0.92, 0.93, 0.92, 0.95];
        assert_eq!(kept(Select::MeanOf3, &run), Some(6));
        // The last evaluation, however good, has no neighbour after it.
        assert_eq!(kept(Select::MeanOf3, &[0.5, 0.6, 0.7, 0.99]), Some(2));
        assert_eq!(kept(Select::MeanOf3, &[0.9, 0.95]), None);
    }

    #[test]
    fn the_score_goes_to_file_and_back_and_an_older_file_scores_by_its_own_figures() {
        let arch = navrl_policy::Arch { hidden: 16, latent: 8, ..navrl_policy::Arch::default() };
        let core = crate::core::LearnerCore::new(arch.clone(), Default::default(), Default::default(), 1);
        let e = Evaluated { version: 7, updates: 100, env_steps: 5000, bundle: core.policy_bundle(), policy: core.policy().unwrap() };
        let val = Summary { success_rate: 0.9, episode_return: navrl_sim::metrics::Stat { mean: 12.5, std: 1.0, n: 240 }, ..Summary::default() };
        // A window's mean, not the kept evaluation's own success.
        let score = Score { success: (0.9 + 0.95 + 0.875) / 3.0, ret: 12.5 };
        let dir = std::env::temp_dir().join(format!("navrl-select-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("best_policy.safetensors");
        std::fs::write(&path, BestPolicy::new(&val, &e, score).to_bundle().to_safetensors()).unwrap();
        let back = BestPolicy::load(&path).unwrap().expect("a best policy");
        assert_eq!((back.score, back.val.success_rate, back.version, back.updates, back.env_steps), (score, 0.9, 7, 100, 5000));
        assert!(!back.beats(score) && back.beats(Score { success: 0.95, ret: 0.0 }));
        // Written before the score was kept: scored by its own validation figures.
        let mut old = BestPolicy::new(&val, &e, score).to_bundle();
        old.meta.remove("navrl.best.score");
        old.seal();
        std::fs::write(&path, old.to_safetensors()).unwrap();
        assert_eq!(BestPolicy::load(&path).unwrap().unwrap().score, Score::of(&val));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
