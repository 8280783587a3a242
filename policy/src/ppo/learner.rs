//! One PPO update over a rollout, top to bottom.

use super::config::PpoConfig;
use super::gae::gae;
use super::gaussian::GaussianPolicy;
use crate::arch::{Arch, Design};
use crate::batch::Batch;
use crate::encoder::Encoder;
use crate::linalg::ensure;
use crate::nn::{Act, Init, Mlp, Param, Params};
use crate::obs::Normalizer;
use crate::optim::Adam;
use crate::real::Real;
use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PpoStats {
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub approx_kl: f32,
    pub clip_fraction: f32,
    pub grad_norm: f32,
}

/// A rollout made ready for minibatches: normalised columns, advantages, returns.
#[derive(Clone, Debug, Default)]
pub struct Prepared<T: Real> {
    pub e: DMatrix<T>,
    pub aprev: DMatrix<T>,
    pub act: DMatrix<T>,
    pub logp: Vec<T>,
    pub adv: Vec<T>,
    pub ret: Vec<T>,
}

#[derive(Clone, Debug)]
pub struct Ppo<T: Real> {
    pub arch: Arch,
    pub design: Design,
    pub cfg: PpoConfig,
    pub encoder: Option<Encoder<T>>,
    pub policy: GaussianPolicy<T>,
    pub value: Mlp<T>,
    pub opt: Adam<T>,
    pub normalizer: Normalizer,
    pub learn_normalizer: bool,
    pub updates: u64,
    pub rng: Pcg64Mcg,
    mb: Prepared<T>,
    df: DMatrix<T>,
    dmean: DMatrix<T>,
    dv: DMatrix<T>,
}

fn gather<T: Real>(src: &DMatrix<T>, idx: &[usize], dst: &mut DMatrix<T>) {
    ensure(dst, src.nrows(), idx.len());
    for (j, &i) in idx.iter().enumerate() {
        dst.column_mut(j).copy_from(&src.column(i));
    }
}

impl<T: Real> Ppo<T> {
    pub fn new(arch: Arch, cfg: PpoConfig, seed: u64) -> Self {
        let design = Design::of(&arch);
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let f = design.feature_dim(&arch);
        let encoder = design.encoder.then(|| Encoder::new(arch.zdim(), arch.adim, arch.latent, design.gated, arch.alpha, &mut rng));
        let policy = GaussianPolicy::new(f, arch.hidden, arch.adim, cfg.init_log_std, &mut rng);
        let value = Mlp::new("ppo.value", &[f, arch.hidden, arch.hidden, 1], Act::Identity, Init::FanIn, Init::FanIn, &mut rng);
        let e = || DMatrix::zeros(0, 0);
        Ppo {
            opt: Adam::new(cfg.lr, cfg.grad_clip),
            normalizer: Normalizer::new(arch.obs.state_dim()),
            learn_normalizer: true,
            updates: 0,
            rng,
            mb: Prepared::default(),
            df: e(),
            dmean: e(),
            dv: e(),
            encoder,
            policy,
            value,
            arch,
            design,
            cfg,
        }
    }

    fn features<'a>(encoder: &'a mut Option<Encoder<T>>, e: &'a DMatrix<T>, aprev: &'a DMatrix<T>) -> &'a DMatrix<T> {
        match encoder {
            Some(enc) => enc.forward(e, aprev),
            None => e,
        }
    }

    fn columns(&self, x: &[f32], rows: usize, normalise: bool) -> DMatrix<T> {
        let n = x.len() / rows;
        let mut tmp = x.to_vec();
        if normalise {
            self.normalizer.apply(x, &mut tmp);
        }
        DMatrix::from_iterator(rows, n, tmp.into_iter().map(T::of_f32))
    }

    /// Normalises the rollout, evaluates V on s and s', and computes GAE.
    pub fn prepare(&mut self, b: &Batch) -> Prepared<T> {
        let (n, zd, ad) = (b.len(), b.obs_dim, b.act_dim);
        assert_eq!(zd, self.arch.zdim(), "batch obs_dim does not match the architecture");
        if self.learn_normalizer {
            let sd = self.arch.obs.state_dim();
            let states: Vec<f32> = (0..n).flat_map(|k| b.obs[k * zd..k * zd + sd].iter().copied()).collect();
            self.normalizer.update(&states);
        }
        let e = self.columns(&b.obs, zd, true);
        let e2 = self.columns(&b.next_obs, zd, true);
        let aprev = self.columns(&b.prev_action, ad, false);
        let act = self.columns(&b.action, ad, false);
        let v: Vec<f64> = {
            let f = Self::features(&mut self.encoder, &e, &aprev).clone();
            self.value.forward(&f).iter().map(|x| x.to_f64()).collect()
        };
        let v2: Vec<f64> = {
            let f = Self::features(&mut self.encoder, &e2, &act).clone();
            self.value.forward(&f).iter().map(|x| x.to_f64()).collect()
        };
        let (mut adv, ret) = gae(&b.stream, &b.seq, &b.reward, &b.done, &b.truncated, &v, &v2, self.cfg.gamma, self.cfg.lambda);
        if self.cfg.normalize_advantages && n > 1 {
            let m = adv.iter().sum::<f64>() / n as f64;
            let s = (adv.iter().map(|a| (a - m).powi(2)).sum::<f64>() / n as f64).sqrt();
            adv.iter_mut().for_each(|a| *a = (*a - m) / (s + 1e-8));
        }
        let logp = if b.logp.is_empty() { vec![T::zero(); n] } else { b.logp.iter().map(|x| T::of_f32(*x)).collect() };
        Prepared { e, aprev, act, logp, adv: adv.into_iter().map(T::f).collect(), ret: ret.into_iter().map(T::f).collect() }
    }

    /// Loss on the minibatch `idx` of `p`; with `grads`, leaves dL/dparams in place.
    pub fn minibatch(&mut self, p: &Prepared<T>, idx: &[usize], grads: bool) -> (T, PpoStats) {
        let m = idx.len();
        let mf = T::f(m as f64);
        let mut mb = std::mem::take(&mut self.mb);
        gather(&p.e, idx, &mut mb.e);
        gather(&p.aprev, idx, &mut mb.aprev);
        gather(&p.act, idx, &mut mb.act);
        let f = Self::features(&mut self.encoder, &mb.e, &mb.aprev).clone();
        let mean = self.policy.mean.forward(&f).clone();
        let v = self.value.forward(&f).clone();
        let eps = T::f(self.cfg.clip);
        let (cv, ce) = (T::f(self.cfg.value_coef), T::f(self.cfg.entropy_coef));
        let ad = self.arch.adim;
        ensure(&mut self.dmean, ad, m);
        ensure(&mut self.dv, 1, m);
        let mut dlogstd = vec![T::zero(); ad];
        let (mut pl, mut vl, mut kl, mut clipped) = (T::zero(), T::zero(), T::zero(), 0usize);
        for (j, &i) in idx.iter().enumerate() {
            let a = mb.act.column(j);
            let mu = mean.column(j);
            let lp = self.policy.log_prob(a.as_slice(), mu.as_slice());
            let ratio = (lp - p.logp[i]).exp();
            let adv = p.adv[i];
            let s1 = ratio * adv;
            let s2 = ratio.max(T::one() - eps).min(T::one() + eps) * adv;
            let (surr, g) = if s1 <= s2 { (s1, ratio * adv) } else { (s2, T::zero()) };
            if g == T::zero() {
                clipped += 1;
            }
            pl -= surr / mf;
            kl += (p.logp[i] - lp) / mf;
            for r in 0..ad {
                let ls = self.policy.log_std.value[r];
                let var = (T::f(2.0) * ls).exp();
                let d = a[r] - mu[r];
                self.dmean[(r, j)] = -g / mf * d / var;
                dlogstd[r] += -g / mf * (d * d / var - T::one());
            }
            let dvv = v[j] - p.ret[i];
            vl += dvv * dvv / mf;
            self.dv[j] = T::f(2.0) * cv * dvv / mf;
        }
        let ent = self.policy.entropy();
        let loss = pl + cv * vl - ce * ent;
        if grads {
            for r in 0..ad {
                self.policy.log_std.grad[r] = dlogstd[r] - ce;
            }
            let need = self.encoder.is_some();
            let dpi = self.policy.mean.backward_with(&self.dmean, true, need).clone();
            let dval = self.value.backward_with(&self.dv, true, need);
            if let Some(enc) = &mut self.encoder {
                ensure(&mut self.df, dpi.nrows(), dpi.ncols());
                for ((o, a), b) in self.df.as_mut_slice().iter_mut().zip(dpi.as_slice().iter()).zip(dval.as_slice().iter()) {
                    *o = *a + *b;
                }
                enc.backward(&self.df);
            }
        }
        self.mb = mb;
        let st = PpoStats {
            policy_loss: pl.to_f32(),
            value_loss: vl.to_f32(),
            entropy: ent.to_f32(),
            approx_kl: kl.to_f32(),
            clip_fraction: clipped as f32 / m as f32,
            grad_norm: 0.0,
        };
        (loss, st)
    }

    fn all_params_mut(&mut self) -> Vec<&mut Param<T>> {
        let mut v = self.policy.params_mut();
        v.extend(self.value.params_mut());
        if let Some(e) = &mut self.encoder {
            v.extend(e.params_mut());
        }
        v
    }

    /// Epochs x minibatches over one rollout.
    pub fn update(&mut self, b: &Batch) -> PpoStats {
        crate::kernels::flush_denormals();
        let p = self.prepare(b);
        let n = b.len();
        let mut idx: Vec<usize> = (0..n).collect();
        let mbs = self.cfg.minibatches.max(1);
        let size = n.div_ceil(mbs);
        let mut last = PpoStats::default();
        for _ in 0..self.cfg.epochs {
            for k in (1..n).rev() {
                let j = self.rng.random_range(0..=k);
                idx.swap(k, j);
            }
            for chunk in idx.chunks(size) {
                let (_, st) = self.minibatch(&p, chunk, true);
                let mut opt = std::mem::replace(&mut self.opt, Adam::new(0.0, None));
                let gn = opt.step(self.all_params_mut());
                self.opt = opt;
                last = PpoStats { grad_norm: gn.to_f32(), ..st };
            }
        }
        self.updates += 1;
        last
    }

    /// Every parameter in export order.
    pub fn params_in_order(&self) -> Vec<&Param<T>> {
        let mut v = vec![];
        if let Some(e) = &self.encoder {
            v.extend(e.params());
        }
        v.extend(self.policy.params());
        v.extend(self.value.params());
        v
    }

    pub fn params_in_order_mut(&mut self) -> Vec<&mut Param<T>> {
        let mut v = vec![];
        if let Some(e) = &mut self.encoder {
            v.extend(e.params_mut());
        }
        v.extend(self.policy.params_mut());
        v.extend(self.value.params_mut());
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arch::Variant;
    use crate::gradcheck::{max_rel_err, numeric};
    use crate::obs::ObsConfig;

    fn rollout(arch: &Arch, n: usize) -> Batch {
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let zd = arch.zdim();
        let mut v = |k: usize, s: f32| -> Vec<f32> { (0..k).map(|_| rng.random_range(-s..s)).collect() };
        Batch {
            obs_dim: zd,
            act_dim: 2,
            obs: v(n * zd, 2.0),
            next_obs: v(n * zd, 2.0),
            action: v(2 * n, 1.2),
            prev_action: v(2 * n, 1.0),
            reward: v(n, 1.0),
            done: (0..n).map(|k| (k % 7 == 6) as u8 as f32).collect(),
            truncated: vec![0.0; n],
            logp: v(n, 1.0).into_iter().map(|x| x - 1.0).collect(),
            stream: (0..n as u64).map(|k| k % 2).collect(),
            seq: (0..n as u64).map(|k| k / 2).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn ppo_loss_gradients_match_finite_differences() {
        for enc in [false, true] {
            let arch = Arch { variant: Variant::Ppo, obs: ObsConfig { sectors: 1, ..Default::default() }, latent: 4, hidden: 6, ppo_encoder: enc, ..Arch::default() };
            let cfg = PpoConfig { entropy_coef: 0.01, clip: 0.3, ..Default::default() };
            let mut ppo = Ppo::<f64>::new(arch.clone(), cfg, 1);
            for v in ppo.policy.mean.layers[2].w.value.iter_mut() {
                *v *= 80.0;
            }
            let b = rollout(&arch, 12);
            let p = ppo.prepare(&b);
            let idx: Vec<usize> = (0..12).collect();
            ppo.minibatch(&p, &idx, true);
            let analytic: Vec<DMatrix<f64>> = ppo.params_in_order().iter().map(|q| q.grad.clone()).collect();
            let values: Vec<DMatrix<f64>> = ppo.params_in_order().iter().map(|q| q.value.clone()).collect();
            for (k, (val, g)) in values.iter().zip(&analytic).enumerate() {
                let num = numeric(val, 1e-6, |x| {
                    let mut q = ppo.clone();
                    q.params_in_order_mut()[k].value.copy_from(x);
                    q.minibatch(&p, &idx, false).0
                });
                let err = max_rel_err(g, &num);
                assert!(err < 1e-5, "encoder={enc} param {} error {err}", ppo.params_in_order()[k].name);
            }
        }
    }
}
