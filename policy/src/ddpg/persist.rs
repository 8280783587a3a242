//! DDPG to and from bundles: the acting policy (what workers and robots load) and the
//! full checkpoint (what a resumed learner needs to continue bit for bit).

use super::{Ddpg, DdpgConfig};
use crate::arch::Arch;
use crate::nn::Params;
use crate::obs::Normalizer;
use crate::weights::{Bundle, WeightsError};

pub(crate) fn put_normalizer(b: &mut Bundle, n: &Normalizer) {
    b.meta.insert("navrl.normalizer".into(), serde_json::to_string(n).expect("normaliser serialises"));
}

pub(crate) fn get_normalizer(b: &Bundle, dim: usize) -> Result<Normalizer, WeightsError> {
    let s = b.meta.get("navrl.normalizer").ok_or(WeightsError::MissingMeta("navrl.normalizer"))?;
    let mut n: Normalizer = serde_json::from_str(s).map_err(|e| WeightsError::Format(format!("normaliser: {e}")))?;
    if n.dim() != dim || n.m2.len() != dim {
        // (also catches a hostile list of another length)
        return Err(WeightsError::Arch(format!("normaliser has {} features, the architecture {}", n.dim(), dim)));
    }
    n.check().map_err(|e| WeightsError::Format(format!("normaliser: {e}")))?;
    n.refresh();
    Ok(n)
}

impl Ddpg<f32> {
    /// Normaliser, encoder and actor: all that acting needs (with `deploy_target`, the
    /// deployed average or the target copies, under the same names).
    pub fn export_policy(&self, version: u64) -> Bundle {
        let mut b = Bundle::new("policy", &self.arch);
        put_normalizer(&mut b, &self.normalizer);
        let (enc, actor) = match (&self.deployed, self.cfg.deploy_target) {
            (Some((e, a)), _) => (e, a),
            (None, true) => (&self.encoder_t, &self.actor_t),
            (None, false) => (&self.encoder, &self.actor),
        };
        if let Some(e) = enc {
            for p in e.params() {
                b.push_param("", p);
            }
        }
        for p in actor.params() {
            b.push_param("", p);
        }
        b.set_version(version);
        b.seal();
        b
    }

    /// Everything: online and target networks, Adam moments, normaliser, counters.
    /// `extra` carries the service's own state (sampling RNG, counters).
    pub fn export_checkpoint(&self, version: u64, extra: &[(&str, String)]) -> Bundle {
        let mut b = Bundle::new("checkpoint", &self.arch);
        put_normalizer(&mut b, &self.normalizer);
        b.meta.insert("navrl.ddpg".into(), serde_json::to_string(&self.cfg).expect("config serialises"));
        b.meta.insert("navrl.updates".into(), self.updates.to_string());
        for (k, v) in extra {
            b.meta.insert(format!("navrl.extra.{k}"), v.clone());
        }
        for (prefix, ps) in self.groups() {
            for p in ps {
                b.push_param(prefix, p);
            }
        }
        for (name, opt) in [("critic", &self.opt_critic), ("actor", &self.opt_actor)] {
            b.meta.insert(format!("navrl.adam.{name}.t"), opt.t.to_string());
            for (i, (m, v)) in opt.m.iter().zip(&opt.v).enumerate() {
                b.push_matrix(&format!("adam.{name}.m.{i}"), m);
                b.push_matrix(&format!("adam.{name}.v.{i}"), v);
            }
        }
        b.set_version(version);
        b.seal();
        b
    }

    /// Rebuilds a learner from a checkpoint; `expect` must match its architecture.
    pub fn from_checkpoint(b: &Bundle, expect: &Arch) -> Result<Ddpg<f32>, WeightsError> {
        b.verify()?;
        if b.meta.get("navrl.kind").map(String::as_str) != Some("checkpoint") {
            return Err(WeightsError::Format("not a checkpoint (navrl.kind)".into()));
        }
        let arch = b.arch(Some(expect))?;
        let cfg: DdpgConfig = serde_json::from_str(b.meta.get("navrl.ddpg").ok_or(WeightsError::MissingMeta("navrl.ddpg"))?)
            .map_err(|e| WeightsError::Format(format!("ddpg config: {e}")))?;
        cfg.validate().map_err(|e| WeightsError::Format(format!("ddpg config: {e}")))?;
        let mut d = Ddpg::<f32>::new(arch.clone(), cfg, 0);
        d.normalizer = get_normalizer(b, arch.obs.state_dim())?;
        d.updates = b.meta.get("navrl.updates").and_then(|v| v.parse().ok()).ok_or(WeightsError::MissingMeta("navrl.updates"))?;
        for (prefix, ps) in d.groups_mut() {
            for p in ps {
                b.load_param(prefix, p)?;
            }
        }
        // Shapes of the moments follow the optimisers' parameter order.
        let critic_shapes: Vec<(usize, usize)> = d.critic_group().iter().map(|p| p.value.shape()).collect();
        let actor_shapes: Vec<(usize, usize)> = d.actor.params().iter().map(|p| p.value.shape()).collect();
        for (name, opt, shapes) in [("critic", &mut d.opt_critic, critic_shapes), ("actor", &mut d.opt_actor, actor_shapes)] {
            opt.t = b.meta.get(&format!("navrl.adam.{name}.t")).and_then(|v| v.parse().ok()).ok_or(WeightsError::MissingMeta("navrl.adam.*.t"))?;
            if opt.t == 0 {
                continue;
            }
            opt.m.clear();
            opt.v.clear();
            for (i, (r, c)) in shapes.into_iter().enumerate() {
                let mut m = nalgebra::DMatrix::zeros(r, c);
                let mut v = nalgebra::DMatrix::zeros(r, c);
                b.load_matrix(&format!("adam.{name}.m.{i}"), &mut m)?;
                b.load_matrix(&format!("adam.{name}.v.{i}"), &mut v)?;
                opt.m.push(m);
                opt.v.push(v);
            }
        }
        Ok(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arch::Variant;
    use crate::batch::Batch;
    use crate::obs::ObsConfig;
    use rand::{RngExt, SeedableRng};

    fn batch(arch: &Arch, n: usize, seed: u64) -> Batch {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let zd = arch.zdim();
        let mut v = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
        Batch { obs_dim: zd, act_dim: 2, obs: v(n * zd), next_obs: v(n * zd), action: v(2 * n), prev_action: v(2 * n), reward: v(n), done: vec![0.0; n], ..Default::default() }
    }

    #[test]
    fn resumed_learner_continues_bit_for_bit() {
        let normed = DdpgConfig { critic_norm: true, ..Default::default() };
        for (variant, cfg) in [(Variant::Full, DdpgConfig::default()), (Variant::NoDr, DdpgConfig::default()), (Variant::Full, normed)] {
            let arch = Arch { variant, obs: ObsConfig { sectors: 3, ..Default::default() }, latent: 8, hidden: 16, ..Arch::default() };
            let mut a = Ddpg::<f32>::new(arch.clone(), cfg.clone(), 9);
            for k in 0..5 {
                a.update(&batch(&arch, 32, k));
            }
            let bytes = a.export_checkpoint(5, &[("rng", "x".into())]).to_safetensors();
            let mut b = Ddpg::<f32>::from_checkpoint(&Bundle::from_safetensors(&bytes).unwrap(), &arch).unwrap();
            assert_eq!(b.cfg, cfg);
            assert_eq!(b.critic2_t.as_ref().unwrap().body.norms.len(), if cfg.critic_norm { 2 } else { 0 });
            for k in 5..10 {
                let sa = a.update(&batch(&arch, 32, k));
                let sb = b.update(&batch(&arch, 32, k));
                assert_eq!(sa, sb, "{variant:?} critic_norm {} update {k}", cfg.critic_norm);
            }
            assert_eq!(a.export_checkpoint(10, &[]).checksum(), b.export_checkpoint(10, &[]).checksum());
        }
    }
}
