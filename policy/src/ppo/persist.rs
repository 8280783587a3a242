//! PPO to and from bundles.

use super::{Ppo, PpoConfig};
use crate::arch::Arch;
use crate::ddpg::persist::{get_normalizer, put_normalizer};
use crate::nn::Params;
use crate::weights::{Bundle, WeightsError};

impl Ppo<f32> {
    /// Normaliser, encoder (if any) and the Gaussian head.
    pub fn export_policy(&self, version: u64) -> Bundle {
        let mut b = Bundle::new("policy", &self.arch);
        put_normalizer(&mut b, &self.normalizer);
        if let Some(e) = &self.encoder {
            for p in e.params() {
                b.push_param("", p);
            }
        }
        for p in self.policy.params() {
            b.push_param("", p);
        }
        b.set_version(version);
        b.seal();
        b
    }

    pub fn export_checkpoint(&self, version: u64, extra: &[(&str, String)]) -> Bundle {
        let mut b = Bundle::new("checkpoint", &self.arch);
        put_normalizer(&mut b, &self.normalizer);
        b.meta.insert("navrl.ppo".into(), serde_json::to_string(&self.cfg).expect("config serialises"));
        b.meta.insert("navrl.updates".into(), self.updates.to_string());
        b.meta.insert("navrl.ppo_rng".into(), serde_json::to_string(&self.rng).expect("rng serialises"));
        for (k, v) in extra {
            b.meta.insert(format!("navrl.extra.{k}"), v.clone());
        }
        for p in self.params_in_order() {
            b.push_param("", p);
        }
        b.meta.insert("navrl.adam.all.t".into(), self.opt.t.to_string());
        for (i, (m, v)) in self.opt.m.iter().zip(&self.opt.v).enumerate() {
            b.push_matrix(&format!("adam.all.m.{i}"), m);
            b.push_matrix(&format!("adam.all.v.{i}"), v);
        }
        b.set_version(version);
        b.seal();
        b
    }

    pub fn from_checkpoint(b: &Bundle, expect: &Arch) -> Result<Ppo<f32>, WeightsError> {
        b.verify()?;
        let arch = b.arch(Some(expect))?;
        let cfg: PpoConfig = serde_json::from_str(b.meta.get("navrl.ppo").ok_or(WeightsError::MissingMeta("navrl.ppo"))?)
            .map_err(|e| WeightsError::Format(format!("ppo config: {e}")))?;
        let mut p = Ppo::<f32>::new(arch.clone(), cfg, 0);
        p.normalizer = get_normalizer(b, arch.obs.state_dim())?;
        p.updates = b.meta.get("navrl.updates").and_then(|v| v.parse().ok()).ok_or(WeightsError::MissingMeta("navrl.updates"))?;
        p.rng = serde_json::from_str(b.meta.get("navrl.ppo_rng").ok_or(WeightsError::MissingMeta("navrl.ppo_rng"))?)
            .map_err(|e| WeightsError::Format(format!("ppo rng: {e}")))?;
        for q in p.params_in_order_mut() {
            b.load_param("", q)?;
        }
        // Adam's moments follow `update`'s order: policy, value, encoder.
        let mut shapes: Vec<(usize, usize)> = p.policy.params().iter().map(|q| q.value.shape()).collect();
        shapes.extend(p.value.params().iter().map(|q| q.value.shape()));
        if let Some(e) = &p.encoder {
            shapes.extend(e.params().iter().map(|q| q.value.shape()));
        }
        p.opt.t = b.meta.get("navrl.adam.all.t").and_then(|v| v.parse().ok()).ok_or(WeightsError::MissingMeta("navrl.adam.all.t"))?;
        if p.opt.t > 0 {
            for (i, (r, c)) in shapes.into_iter().enumerate() {
                let mut m = nalgebra::DMatrix::zeros(r, c);
                let mut v = nalgebra::DMatrix::zeros(r, c);
                b.load_matrix(&format!("adam.all.m.{i}"), &mut m)?;
                b.load_matrix(&format!("adam.all.v.{i}"), &mut v)?;
                p.opt.m.push(m);
                p.opt.v.push(v);
            }
        }
        Ok(p)
    }
}
