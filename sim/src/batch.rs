//! Many environments stepped together, as a rollout worker runs them, with a source
//! of episodes that mixes training layouts.

use crate::env::{Env, EnvConfig, EnvCut, StepResult};
use crate::metrics::EpisodeMetrics;
use crate::scenario::generator::{generate_with, splitmix, GenConfig, Split};
use crate::scenario::Scenario;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Chooses what the next episode is.
pub trait EpisodeSource: Send {
    fn next_episode(&mut self) -> (Arc<Scenario>, usize, u64);
    /// The source as a pool of generated layouts, for cuts.
    fn as_pool(&self) -> Option<&ScenarioPool> {
        None
    }
    fn as_pool_mut(&mut self) -> Option<&mut ScenarioPool> {
        None
    }
}

/// A fixed scenario, legs in turn.
pub struct FixedSource {
    pub scenario: Arc<Scenario>,
    rng: Pcg64Mcg,
}

impl FixedSource {
    pub fn new(scenario: Arc<Scenario>, seed: u64) -> Self {
        FixedSource { scenario, rng: Pcg64Mcg::seed_from_u64(seed) }
    }
}

impl EpisodeSource for FixedSource {
    fn next_episode(&mut self) -> (Arc<Scenario>, usize, u64) {
        let leg = self.rng.random_range(0..self.scenario.legs.len());
        (self.scenario.clone(), leg, self.rng.random())
    }
}

/// A growing pool of generated layouts of one split: it starts small (start-up stays
/// fast) and adds a new layout every `grow_every` episodes until it holds `capacity`,
/// then replaces a random one, so training sees an ever wider set of layouts.
pub struct ScenarioPool {
    split: Split,
    gen: GenConfig,
    pool: Vec<Arc<Scenario>>,
    /// The generator index of each layout in `pool`.
    indices: Vec<u64>,
    next_index: u64,
    stride: u64,
    capacity: usize,
    grow_every: u32,
    since: u32,
    rng: Pcg64Mcg,
}

impl ScenarioPool {
    /// `stream` picks which layouts this pool visits: pools with different streams
    /// interleave the split's indices (worker k of n takes k, k + n, ...).
    #[allow(clippy::too_many_arguments)]
    pub fn new(split: Split, gen: GenConfig, seed: u64, stream: u64, streams: u64, initial: usize, capacity: usize, grow_every: u32) -> crate::error::Result<Self> {
        let mut p = ScenarioPool {
            split,
            gen,
            pool: Vec::new(),
            indices: Vec::new(),
            next_index: stream,
            stride: streams.max(1),
            capacity: capacity.max(1),
            grow_every: grow_every.max(1),
            since: 0,
            rng: Pcg64Mcg::seed_from_u64(splitmix(seed ^ 0x9001)),
        };
        for _ in 0..initial.max(1) {
            p.add()?;
        }
        Ok(p)
    }

    fn add(&mut self) -> crate::error::Result<()> {
        let s = Arc::new(generate_with(&self.gen, self.split, self.next_index)?);
        if self.pool.len() < self.capacity {
            self.pool.push(s);
            self.indices.push(self.next_index);
        } else {
            let k = self.rng.random_range(0..self.pool.len());
            self.pool[k] = s;
            self.indices[k] = self.next_index;
        }
        self.next_index += self.stride;
        Ok(())
    }

    /// The pool's state: which layouts it holds (they are regenerated from their
    /// indices, the generator being deterministic) and where its draws are.
    pub fn cut(&self) -> PoolCut {
        PoolCut { indices: self.indices.clone(), next_index: self.next_index, since: self.since, rng: self.rng.clone() }
    }

    /// Rebuilds the pool `cut` describes, with this pool's split, generator, stride and limits.
    pub fn restore(&mut self, cut: &PoolCut) -> crate::error::Result<()> {
        if cut.indices.is_empty() || cut.indices.len() > self.capacity {
            return Err(crate::error::SimError::invalid("pool cut", "indices", format!("{} layouts, want 1..={}", cut.indices.len(), self.capacity)));
        }
        self.pool = cut.indices.iter().map(|&i| generate_with(&self.gen, self.split, i).map(Arc::new)).collect::<crate::error::Result<_>>()?;
        self.indices = cut.indices.clone();
        (self.next_index, self.since, self.rng) = (cut.next_index, cut.since, cut.rng.clone());
        Ok(())
    }

    /// The layout of generator index `index`: the pool's own if it holds it, else
    /// generated again with the pool's split and generator.
    pub fn layout(&self, index: u64) -> crate::error::Result<Arc<Scenario>> {
        match self.indices.iter().position(|&i| i == index) {
            Some(k) => Ok(self.pool[k].clone()),
            None => generate_with(&self.gen, self.split, index).map(Arc::new),
        }
    }

    pub fn split(&self) -> Split {
        self.split
    }

    pub fn len(&self) -> usize {
        self.pool.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pool.is_empty()
    }

    /// How many distinct layouts this pool has generated.
    pub fn generated(&self) -> u64 {
        (self.next_index) / self.stride
    }
}

impl EpisodeSource for ScenarioPool {
    fn as_pool(&self) -> Option<&ScenarioPool> {
        Some(self)
    }
    fn as_pool_mut(&mut self) -> Option<&mut ScenarioPool> {
        Some(self)
    }
    fn next_episode(&mut self) -> (Arc<Scenario>, usize, u64) {
        self.since += 1;
        if self.since >= self.grow_every {
            self.since = 0;
            if let Err(e) = self.add() {
                tracing::warn!("scenario pool: {e}; keeping the current pool");
            }
        }
        let s = self.pool[self.rng.random_range(0..self.pool.len())].clone();
        let leg = self.rng.random_range(0..s.legs.len());
        (s, leg, self.rng.random())
    }
}

/// A `ScenarioPool`'s state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoolCut {
    pub indices: Vec<u64>,
    pub next_index: u64,
    pub since: u32,
    pub rng: Pcg64Mcg,
}

/// One environment of a `BatchEnv` mid-episode: its layout's generator index and
/// the episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BatchEnvCut {
    pub layout: u64,
    pub episode: EnvCut,
}

/// A reverse curriculum's start (Florensa et al., 2017): `from` metres short of the goal
/// on the leg's guide path, plus `progress` (0 to 1) of the rest of that path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartDistance {
    pub from: f32,
    pub progress: f32,
}

impl StartDistance {
    /// The start's distance from the goal on a guide path this long; none once the
    /// curriculum is over (the leg's own start).
    pub fn within(&self, path_length: f32) -> Option<f32> {
        (self.progress < 1.0).then(|| self.from + (path_length - self.from).max(0.0) * self.progress.max(0.0))
    }
}

/// The distance from the goal that `start` puts an episode of `leg` at.
fn start_within(start: Option<StartDistance>, sc: &Scenario, leg: usize) -> Option<f32> {
    start.and_then(|st| st.within(sc.legs[leg % sc.legs.len()].guide.length()))
}

/// M environments stepped in lockstep.
pub struct BatchEnv {
    pub envs: Vec<Env>,
    /// Where new episodes start: none, the leg's own start.
    pub start: Option<StartDistance>,
    source: Box<dyn EpisodeSource>,
    /// Episodes that ended, in the order they ended; drain it.
    pub finished: Vec<EpisodeMetrics>,
    results: Vec<StepResult>,
}

impl BatchEnv {
    /// `start`: where the first episodes start (none: the legs' own starts).
    pub fn new(m: usize, mut source: Box<dyn EpisodeSource>, cfg: EnvConfig, start: Option<StartDistance>) -> BatchEnv {
        let envs = (0..m)
            .map(|_| {
                let (sc, leg, seed) = source.next_episode();
                let mut e = Env::new(sc, cfg.clone());
                e.reset_within(leg, seed, start_within(start, &e.scenario, leg));
                e
            })
            .collect();
        BatchEnv { envs, start, source, finished: Vec::new(), results: Vec::with_capacity(m) }
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Steps every environment with its action. Ended episodes keep their final
    /// state (so that the terminal observation can be read) until `reset_finished`.
    pub fn step(&mut self, actions: &[[f32; 2]]) -> &[StepResult] {
        self.results.clear();
        for (e, a) in self.envs.iter_mut().zip(actions) {
            let r = e.step(*a);
            if r.outcome.is_some() {
                self.finished.push(e.metrics());
            }
            self.results.push(r);
        }
        &self.results
    }

    /// Starts new episodes where the last ones ended; returns their indices.
    pub fn reset_finished(&mut self, out: &mut Vec<usize>) {
        out.clear();
        for (i, e) in self.envs.iter_mut().enumerate() {
            if e.outcome().is_some() {
                let (sc, leg, seed) = self.source.next_episode();
                if !Arc::ptr_eq(&sc, &e.scenario) {
                    *e = Env::new(sc, e.cfg.clone());
                }
                e.reset_within(leg, seed, start_within(self.start, &e.scenario, leg));
                out.push(i);
            }
        }
    }

    pub fn memory_bytes(&self) -> usize {
        self.envs.iter().map(|e| e.memory_bytes()).sum()
    }

    /// Every environment's layout and episode (None unless the source is a pool of
    /// generated layouts).
    pub fn cut(&self) -> Option<(PoolCut, Vec<BatchEnvCut>)> {
        let pool = self.source.as_pool()?;
        let envs = self.envs.iter().map(|e| Some(BatchEnvCut { layout: e.scenario.spec.info.get("index")?.parse().ok()?, episode: e.cut() })).collect::<Option<Vec<_>>>()?;
        Some((pool.cut(), envs))
    }

    /// Rebuilds the pool and every environment's episode from a cut.
    pub fn restore(&mut self, pool: &PoolCut, envs: &[BatchEnvCut]) -> crate::error::Result<()> {
        let bad = |why: String| crate::error::SimError::invalid("batch cut", "envs", why);
        if envs.len() != self.envs.len() {
            return Err(bad(format!("{} environments in the cut, {} here", envs.len(), self.envs.len())));
        }
        let p = self.source.as_pool_mut().ok_or_else(|| bad("the episode source is not a scenario pool".into()))?;
        p.restore(pool)?;
        for (e, c) in self.envs.iter_mut().zip(envs) {
            let sc = p.layout(c.layout)?;
            if c.episode.leg >= sc.legs.len() {
                return Err(bad(format!("leg {} of layout {} with {} legs", c.episode.leg, c.layout, sc.legs.len())));
            }
            *e = Env::new(sc, e.cfg.clone());
            e.restore(&c.episode);
        }
        Ok(())
    }
}
