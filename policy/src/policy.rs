//! The acting policy: what rollout workers, evaluators and the robot run. Built from
//! a policy bundle (normaliser + encoder + actor, or PPO's Gaussian head).
//!
//! `decide` is the batch-1 decision of the robot: normalise, encode, act, with no
//! heap allocation (buffers are sized once; `tests/zero_alloc.rs` counts). One state
//! at a time goes through `Decision`, the same networks laid out for batch 1.

use crate::actor::Actor;
use crate::arch::{Arch, Design};
use crate::decision::Decision;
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
    // Private: `plan` is built from them once.
    encoder: Option<Encoder<f32>>,
    head: Head,
    plan: Decision,
    e: DMatrix<f32>,
    aprev: DMatrix<f32>,
    norm: Vec<f32>,
}

impl Policy {
    /// Loads and checks a policy bundle; `expect` pins the architecture.
    pub fn from_bundle(b: &Bundle, expect: Option<&Arch>) -> Result<Policy, WeightsError> {
        b.verify()?;
        let arch = b.arch(expect)?;
        b.check_fits(&arch)?;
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
        let (zd, ad) = (arch.zdim(), arch.adim);
        let plan = match &head {
            Head::Deterministic(a) => Decision::new(encoder.as_ref(), &a.body, Some(a), zd, ad),
            Head::Gaussian(g) => Decision::new(encoder.as_ref(), &g.mean, None, zd, ad),
        };
        // `norm` sized for one state: the decision allocates nothing.
        Ok(Policy { version: b.version(), arch, normalizer, encoder, head, plan, e: DMatrix::zeros(0, 0), aprev: DMatrix::zeros(0, 0), norm: vec![0.0; zd] })
    }

    /// The networks' batch forward pass, for any number of states (tests compare it
    /// with the batch-1 plan).
    pub fn act_batch(&mut self, raw: &[f32], prev: &[f32], out: &mut [f32]) {
        crate::kernels::flush_denormals();
        self.load(raw, prev);
        let e = std::mem::take(&mut self.e);
        let a = std::mem::take(&mut self.aprev);
        let y = self.forward(&e, &a);
        out.copy_from_slice(y.as_slice());
        self.e = e;
        self.aprev = a;
    }

    pub fn from_safetensors(bytes: &[u8], expect: Option<&Arch>) -> Result<Policy, WeightsError> {
        Policy::from_bundle(&Bundle::from_safetensors(bytes)?, expect)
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
        let zd = self.arch.zdim();
        if raw.len() == zd && prev.len() == self.arch.adim && out.len() == self.arch.adim {
            crate::kernels::flush_denormals();
            self.normalizer.apply(raw, &mut self.norm[..zd]);
            self.plan.decide(&self.norm[..zd], prev, out);
            return;
        }
        self.act_batch(raw, prev, out);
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
        let arch = Arch { obs: ObsConfig { sectors: 2, ..Default::default() }, latent: 6, hidden: 12, ..Arch::default() };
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
        let wrong = Arch { hidden: 13, ..arch.clone() };
        assert!(Policy::from_safetensors(&bytes, Some(&wrong)).is_err());
    }

    /// Metadata a hostile peer could send: refused with a reason, never a panic or a
    /// huge allocation.
    #[test]
    fn hostile_metadata_is_refused() {
        let arch = Arch { hidden: 16, latent: 8, ..Arch::default() };
        let good = Ddpg::<f32>::new(arch.clone(), DdpgConfig::default(), 1).export_policy(2);
        let tamper = |key: &str, f: &dyn Fn(&mut serde_json::Value)| {
            let mut b = good.clone();
            let mut v: serde_json::Value = serde_json::from_str(&b.meta[key]).unwrap();
            f(&mut v);
            b.meta.insert(key.into(), v.to_string());
            b.seal();
            Policy::from_bundle(&b, None).map(|_| ()).unwrap_err().to_string()
        };
        assert!(tamper("navrl.normalizer", &|v| v["clip"] = (-1.0).into()).contains("clip"));
        assert!(tamper("navrl.normalizer", &|v| v["eps"] = 0.0.into()).contains("eps"));
        assert!(tamper("navrl.arch", &|v| v["hidden"] = 1_000_000.into()).contains("hidden"));
        assert!(tamper("navrl.arch", &|v| v["hidden"] = 4096.into()).contains("holds"));
        assert!(tamper("navrl.arch", &|v| v["beta"] = f64::NAN.into()).contains("beta") || tamper("navrl.arch", &|v| v["beta"] = (-1.0).into()).contains("beta"));
    }

    /// The batch-1 plan against the networks' own forward pass, for every variant and
    /// at the benchmark's size (where the products take the shifted, tiled paths).
    #[test]
    fn batch_one_plan_matches_the_networks() {
        use crate::Variant;
        for (variant, hidden, latent) in [(Variant::Full, 256, 32), (Variant::Full, 12, 6), (Variant::NoDr, 64, 32), (Variant::NoGate, 40, 16), (Variant::NoSmooth, 33, 8), (Variant::Ppo, 64, 32)] {
            let arch = Arch { obs: ObsConfig { sectors: 4, ..Default::default() }, latent, hidden, variant, ..Arch::default() };
            // Output layers scaled up from their small initialisation, so that the
            // actions are far from 0 and tanh is not linear.
            let bundle = if variant.is_ppo() {
                let mut l = crate::Ppo::<f32>::new(arch.clone(), crate::PpoConfig::default(), 3);
                l.policy.mean.layers.last_mut().unwrap().w.value *= 100.0;
                l.export_policy(1)
            } else {
                let mut l = Ddpg::<f32>::new(arch.clone(), DdpgConfig { deploy_target: false, ..DdpgConfig::default() }, 3);
                l.actor.body.layers.last_mut().unwrap().w.value *= 300.0;
                l.export_policy(1)
            };
            let mut p = Policy::from_bundle(&bundle, Some(&arch)).unwrap();
            let mut big = 0.0f32;
            for s in 0..20 {
                let raw: Vec<f32> = (0..arch.zdim()).map(|i| (((i * 7 + s * 13) % 23) as f32 - 11.0) * 0.4).collect();
                let prev = [0.3 - s as f32 * 0.03, -0.2];
                let (mut one, mut batch) = ([0.0f32; 2], [0.0f32; 2]);
                p.act(&raw, &prev, &mut one);
                p.act_batch(&raw, &prev, &mut batch);
                for (x, y) in one.iter().zip(&batch) {
                    assert!((x - y).abs() < 1e-6, "{variant:?} H {hidden}: {one:?} vs {batch:?}");
                }
                big = big.max(one[0].abs());
            }
            assert!(big > 0.1, "{variant:?}: actions too small to compare ({big})");
        }
    }
}
