//! The acting policy: what rollout workers, evaluators and the robot run. Built from
//! a policy bundle (normaliser + encoder + actor, or PPO's Gaussian head).
//!
//! `decide` is the batch-1 decision of the robot: normalise, encode, act, with no
//! heap allocation (buffers are sized once; `tests/zero_alloc.rs` counts).

use crate::actor::Actor;
use crate::arch::{Arch, Design};
use crate::ddpg::persist::get_normalizer;
use crate::encoder::Encoder;
use crate::linalg::ensure;
use crate::nn::Params;
use crate::obs::Normalizer;
use crate::ppo::GaussianPolicy;
use crate::weights::{Bundle, WeightsError};
use nalgebra::DMatrix;
use rand::Rng;

#[derive(Clone, Debug)]
pub enum Head {
    Deterministic(Actor<f32>),
    Gaussian(GaussianPolicy<f32>),
}

#[derive(Clone, Debug)]
pub struct Policy {
    pub arch: Arch,
    pub version: u64,
    pub normalizer: Normalizer,
    pub encoder: Option<Encoder<f32>>,
    pub head: Head,
    e: DMatrix<f32>,
    aprev: DMatrix<f32>,
    norm: Vec<f32>,
}

impl Policy {
    /// Loads and checks a policy bundle; `expect` pins the architecture.
    pub fn from_bundle(b: &Bundle, expect: Option<&Arch>) -> Result<Policy, WeightsError> {
        b.verify()?;
        let arch = b.arch(expect)?;
        let design = Design::of(&arch);
        let normalizer = get_normalizer(b, arch.obs.state_dim())?;
        let mut rng = rand::rngs::SmallRng::seed_from_u64_compat(0);
        let f = design.feature_dim(&arch);
        let mut encoder = design.encoder.then(|| Encoder::new(arch.zdim(), arch.adim, arch.latent, design.gated, arch.alpha, &mut rng));
        if let Some(e) = &mut encoder {
            for p in e.params_mut() {
                b.load_param("", p)?;
            }
        }
        let head = if arch.variant.is_ppo() {
            let mut g = GaussianPolicy::new(f, arch.hidden, arch.adim, 0.0, &mut rng);
            for p in g.params_mut() {
                b.load_param("", p)?;
            }
            Head::Gaussian(g)
        } else {
            let mut a = Actor::new(f, arch.hidden, arch.adim, design.beta, &mut rng);
            for p in a.params_mut() {
                b.load_param("", p)?;
            }
            Head::Deterministic(a)
        };
        let mut p = Policy { version: b.version(), arch, normalizer, encoder, head, e: DMatrix::zeros(0, 0), aprev: DMatrix::zeros(0, 0), norm: vec![] };
        p.reserve(1);
        Ok(p)
    }

    pub fn from_safetensors(bytes: &[u8], expect: Option<&Arch>) -> Result<Policy, WeightsError> {
        Policy::from_bundle(&Bundle::from_safetensors(bytes)?, expect)
    }

    /// Sizes the buffers for batches of `n` (so that acting on `n` allocates nothing).
    pub fn reserve(&mut self, n: usize) {
        let zd = self.arch.zdim();
        ensure(&mut self.e, zd, n);
        ensure(&mut self.aprev, self.arch.adim, n);
        self.norm.resize(zd * n, 0.0);
        let (e, a) = (self.e.clone(), self.aprev.clone());
        self.forward(&e, &a);
    }

    fn forward(&mut self, e: &DMatrix<f32>, aprev: &DMatrix<f32>) -> &DMatrix<f32> {
        let z = match &mut self.encoder {
            Some(enc) => enc.forward(e, aprev),
            None => e,
        };
        match &mut self.head {
            Head::Deterministic(a) => a.forward(z),
            Head::Gaussian(g) => g.mean.forward(z),
        }
    }

    fn load(&mut self, raw: &[f32], prev: &[f32]) {
        let (zd, ad) = (self.arch.zdim(), self.arch.adim);
        let n = raw.len() / zd;
        assert!(raw.len() == n * zd && prev.len() == n * ad, "policy input sizes");
        ensure(&mut self.e, zd, n);
        ensure(&mut self.aprev, ad, n);
        if self.norm.len() < n * zd {
            self.norm.resize(n * zd, 0.0);
        }
        self.normalizer.apply(raw, &mut self.norm[..n * zd]);
        self.e.as_mut_slice().copy_from_slice(&self.norm[..n * zd]);
        self.aprev.as_mut_slice().copy_from_slice(prev);
    }

    /// Deterministic actions (the mean for PPO) for `n` raw stacked states laid end
    /// to end, with their previous actions; writes n x adim into `out`.
    pub fn act(&mut self, raw: &[f32], prev: &[f32], out: &mut [f32]) {
        crate::kernels::flush_denormals();
        self.load(raw, prev);
        let e = std::mem::take(&mut self.e);
        let a = std::mem::take(&mut self.aprev);
        let y = self.forward(&e, &a);
        out.copy_from_slice(y.as_slice());
        self.e = e;
        self.aprev = a;
    }

    /// The robot's batch-1 decision. No heap allocation after construction.
    pub fn decide(&mut self, raw: &[f32], prev: [f32; 2]) -> [f32; 2] {
        let mut out = [0.0f32; 2];
        self.act(raw, &prev, &mut out[..self.arch.adim.min(2)]);
        out
    }

    /// PPO: samples actions around the mean and writes their log-probabilities.
    /// DDPG heads write the deterministic action and logp = 0.
    pub fn sample<R: Rng + ?Sized>(&mut self, raw: &[f32], prev: &[f32], out: &mut [f32], logp: &mut [f32], rng: &mut R) {
        self.act(raw, prev, out);
        let ad = self.arch.adim;
        match &self.head {
            Head::Gaussian(g) => {
                for (k, lp) in logp.iter_mut().enumerate() {
                    let mean: Vec<f32> = out[k * ad..(k + 1) * ad].to_vec();
                    *lp = g.sample(&mean, &mut out[k * ad..(k + 1) * ad], rng);
                }
            }
            Head::Deterministic(_) => logp.iter_mut().for_each(|l| *l = 0.0),
        }
    }
}

/// `SeedableRng` for the throwaway RNG that only sizes freshly built networks.
trait SeedCompat {
    fn seed_from_u64_compat(s: u64) -> Self;
}

impl SeedCompat for rand::rngs::SmallRng {
    fn seed_from_u64_compat(s: u64) -> Self {
        use rand::SeedableRng;
        rand::rngs::SmallRng::seed_from_u64(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddpg::{Ddpg, DdpgConfig};
    use crate::obs::ObsConfig;

    #[test]
    fn exported_policy_acts_like_the_learner() {
        let arch = Arch { obs: ObsConfig { sectors: 2 }, latent: 6, hidden: 12, ..Arch::default() };
        let mut d = Ddpg::<f32>::new(arch.clone(), DdpgConfig { deploy_target: false, ..DdpgConfig::default() }, 2);
        d.normalizer.update(&(0..17 * 40).map(|i| (i % 13) as f32 * 0.3).collect::<Vec<_>>());
        let bytes = d.export_policy(4).to_safetensors();
        let mut p = Policy::from_safetensors(&bytes, Some(&arch)).unwrap();
        assert_eq!(p.version, 4);
        let raw: Vec<f32> = (0..arch.zdim() * 3).map(|i| (i % 7) as f32 - 3.0).collect();
        let prev = [0.1f32, -0.2, 0.3, 0.0, -0.5, 0.5];
        let mut out = [0.0f32; 6];
        p.act(&raw, &prev, &mut out);
        let mut norm = vec![0.0; raw.len()];
        d.normalizer.apply(&raw, &mut norm);
        let e = DMatrix::from_column_slice(arch.zdim(), 3, &norm);
        let a = DMatrix::from_column_slice(2, 3, &prev);
        let want = d.act_normalized(&e, &a).clone();
        for (x, y) in out.iter().zip(want.iter()) {
            assert!((x - y).abs() < 1e-6);
        }
        let one = p.decide(&raw[..arch.zdim()], [0.1, -0.2]);
        assert!((one[0] - out[0]).abs() < 1e-5 && (one[1] - out[1]).abs() < 1e-5);
        let wrong = Arch { hidden: 13, ..arch };
        assert!(Policy::from_safetensors(&bytes, Some(&wrong)).is_err());
    }
}
