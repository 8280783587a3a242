//! Many environments stepped together, as a rollout worker runs them, with a source
//! of episodes that mixes training layouts.

use crate::env::{Env, EnvConfig, StepResult};
use crate::metrics::EpisodeMetrics;
use crate::scenario::generator::{generate, splitmix, Split};
use crate::scenario::Scenario;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::sync::Arc;

/// Chooses what the next episode is.
pub trait EpisodeSource: Send {
    fn next_episode(&mut self) -> (Arc<Scenario>, usize, u64);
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
    pool: Vec<Arc<Scenario>>,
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
    pub fn new(split: Split, seed: u64, stream: u64, streams: u64, initial: usize, capacity: usize, grow_every: u32) -> crate::error::Result<Self> {
        let mut p = ScenarioPool {
            split,
            pool: Vec::new(),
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
        let s = Arc::new(generate(self.split, self.next_index)?);
        self.next_index += self.stride;
        if self.pool.len() < self.capacity {
            self.pool.push(s);
        } else {
            let k = self.rng.random_range(0..self.pool.len());
            self.pool[k] = s;
        }
        Ok(())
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

/// M environments stepped in lockstep.
pub struct BatchEnv {
    pub envs: Vec<Env>,
    source: Box<dyn EpisodeSource>,
    /// Episodes that ended, in the order they ended; drain it.
    pub finished: Vec<EpisodeMetrics>,
    results: Vec<StepResult>,
}

impl BatchEnv {
    pub fn new(m: usize, mut source: Box<dyn EpisodeSource>, cfg: EnvConfig) -> BatchEnv {
        let envs = (0..m)
            .map(|_| {
                let (sc, leg, seed) = source.next_episode();
                let mut e = Env::new(sc, cfg.clone());
                e.reset(leg, seed);
                e
            })
            .collect();
        BatchEnv { envs, source, finished: Vec::new(), results: Vec::with_capacity(m) }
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
                e.reset(leg, seed);
                out.push(i);
            }
        }
    }

    pub fn memory_bytes(&self) -> usize {
        self.envs.iter().map(|e| e.memory_bytes()).sum()
    }
}
