//! One DDPG update, top to bottom.
//!
//! Which losses train the encoder: the critic's TD loss (eq. 7) plus the L1 sparsity
//! term of eq. 13. The actor's part of eq. 13 (-Q + lambda2 smoothness) trains the
//! actor only, on a detached z^. Letting the actor's gradient into the encoder lets
//! it move the representation to inflate Q instead of improving the policy; the
//! critic's regression target is the stable signal for a representation (the same
//! choice as SAC-AE and DrQ). `tests::actor_step_leaves_the_encoder_alone` holds it.
//! `ddpg.actor_trains_encoder` is the other reading, the whole of eq. 13 into the
//! encoder (`tests::joint_loss_gradient_reaches_the_encoder`), so that the choice is
//! measured (`navrl experiment`'s `joint-encoder` row).

use super::config::DdpgConfig;
use crate::actor::Actor;
use crate::arch::{Arch, Design};
use crate::batch::Batch;
use crate::critic::Critic;
use crate::encoder::Encoder;
use crate::linalg::ensure;
use crate::nn::{Param, Params};
use crate::obs::Normalizer;
use crate::optim::Adam;
use crate::real::Real;
use nalgebra::DMatrix;
use rand::SeedableRng;

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub q_mean: f32,
    pub target_mean: f32,
    /// Mean |z^| per latent unit (the sparsity term before lambda1).
    pub z_l1: f32,
    /// Mean ||a - a_{t-1}||^2 (the smoothness term before lambda2).
    pub smooth: f32,
    pub critic_grad_norm: f32,
    pub actor_grad_norm: f32,
}

#[derive(Clone, Debug)]
pub struct Ddpg<T: Real> {
    pub arch: Arch,
    pub design: Design,
    pub cfg: DdpgConfig,
    pub encoder: Option<Encoder<T>>,
    pub encoder_t: Option<Encoder<T>>,
    pub actor: Actor<T>,
    pub actor_t: Actor<T>,
    pub critic: Critic<T>,
    pub critic_t: Critic<T>,
    /// The twin of clipped double-Q (`twin_critic`) and its target.
    pub critic2: Option<Critic<T>>,
    pub critic2_t: Option<Critic<T>>,
    /// The deployed average (`deploy_tau`), when there is one.
    pub deployed: Option<(Option<Encoder<T>>, Actor<T>)>,
    pub opt_critic: Adam<T>,
    pub opt_actor: Adam<T>,
    pub normalizer: Normalizer,
    /// Whether `update` folds each batch's states into the normaliser.
    pub learn_normalizer: bool,
    pub updates: u64,
    /// The actor's loss, smoothness term and gradient norm at its last step
    /// (`policy_delay`): reported by the updates that skip it.
    last_actor: [f32; 3],
    // Batch buffers, reused across updates.
    e: DMatrix<T>,
    e2: DMatrix<T>,
    aprev: DMatrix<T>,
    act: DMatrix<T>,
    reward: Vec<T>,
    /// gamma^horizon (1 - done): what the target critic's value is weighed by.
    bootstrap: Vec<T>,
    /// The action before each next state: `act` for one step, the horizon's last for n.
    alast: DMatrix<T>,
    /// Importance weights of the critic's loss; empty: 1 each.
    weight: Vec<T>,
    /// Importance weights of the actor's loss; empty: 1 each.
    actor_weight: Vec<T>,
    /// |Q - y| of the first critic at the last critic step: new priorities.
    td_abs: Vec<f32>,
    z: DMatrix<T>,
    y: DMatrix<T>,
    dq: DMatrix<T>,
    dq2: DMatrix<T>,
    a2: DMatrix<T>,
    dz: DMatrix<T>,
    da: DMatrix<T>,
    scratch: Vec<f32>,
}

impl<T: Real> Ddpg<T> {
    pub fn new(arch: Arch, cfg: DdpgConfig, seed: u64) -> Self {
        let design = Design::of(&arch);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let f = design.feature_dim(&arch);
        let encoder = design.encoder.then(|| Encoder::new(arch.zdim(), arch.adim, arch.latent, design.gated, arch.alpha, &mut rng));
        let actor = Actor::new(f, arch.hidden, arch.adim, design.beta, &mut rng);
        let critic = Critic::named("critic", f, arch.adim, arch.hidden, cfg.critic_norm, &mut rng);
        // Drawn last, so the other networks start as they do without a twin.
        let critic2 = cfg.twin_critic.then(|| Critic::named("critic2", f, arch.adim, arch.hidden, cfg.critic_norm, &mut rng));
        let e = || DMatrix::zeros(0, 0);
        Ddpg {
            critic2_t: critic2.clone(),
            critic2,
            deployed: (cfg.deploy_target && cfg.deploy_tau > 0.0).then(|| (encoder.clone(), actor.clone())),
            encoder_t: encoder.clone(),
            actor_t: actor.clone(),
            critic_t: critic.clone(),
            encoder,
            actor,
            critic,
            opt_critic: Adam::new(cfg.critic_lr, cfg.grad_clip),
            opt_actor: Adam::new(cfg.actor_lr, cfg.grad_clip),
            normalizer: Normalizer::new(arch.obs.state_dim()),
            learn_normalizer: true,
            updates: 0,
            last_actor: [0.0; 3],
            e: e(),
            e2: e(),
            aprev: e(),
            act: e(),
            reward: vec![],
            bootstrap: vec![],
            alast: e(),
            weight: vec![],
            actor_weight: vec![],
            td_abs: vec![],
            z: e(),
            y: e(),
            dq: e(),
            dq2: e(),
            a2: e(),
            dz: e(),
            da: e(),
            scratch: vec![],
            arch,
            design,
            cfg,
        }
    }

    /// What the critic's optimiser trains, in its fixed order: critic, twin, encoder.
    pub fn critic_group(&self) -> Vec<&Param<T>> {
        let mut ps = self.critic.params();
        if let Some(c) = &self.critic2 {
            ps.extend(c.params());
        }
        if let Some(e) = &self.encoder {
            ps.extend(e.params());
        }
        ps
    }

    pub fn critic_group_mut(&mut self) -> Vec<&mut Param<T>> {
        Self::critic_group_of(&mut self.critic, &mut self.critic2, &mut self.encoder)
    }

    /// The same over the fields, so that the optimiser (another field) can borrow too.
    fn critic_group_of<'a>(critic: &'a mut Critic<T>, twin: &'a mut Option<Critic<T>>, encoder: &'a mut Option<Encoder<T>>) -> Vec<&'a mut Param<T>> {
        let mut ps = critic.params_mut();
        if let Some(c) = twin {
            ps.extend(c.params_mut());
        }
        if let Some(e) = encoder {
            ps.extend(e.params_mut());
        }
        ps
    }

    /// lambda2 as the variant applies it.
    fn lambda2(&self) -> T {
        if self.design.smooth { T::f(self.cfg.lambda2) } else { T::zero() }
    }

    /// Loads a batch: folds its states into the normaliser (if learning it), then
    /// normalises into the column matrices.
    pub fn load_batch(&mut self, b: &Batch) {
        let (n, zd, ad) = (b.len(), b.obs_dim, b.act_dim);
        assert_eq!(zd, self.arch.zdim(), "batch obs_dim does not match the architecture");
        assert_eq!(ad, self.arch.adim, "batch act_dim does not match the architecture");
        if self.learn_normalizer {
            let sd = self.arch.obs.state_dim();
            self.scratch.clear();
            for k in 0..n {
                self.scratch.extend_from_slice(&b.obs[k * zd..k * zd + sd]);
            }
            let states = std::mem::take(&mut self.scratch);
            self.normalizer.update(&states);
            self.scratch = states;
        }
        let norm = &self.normalizer;
        let mut tmp = vec![0.0f32; n * zd];
        for (dst, src) in [(&mut self.e, &b.obs), (&mut self.e2, &b.next_obs)] {
            norm.apply(src, &mut tmp);
            ensure(dst, zd, n);
            for (d, s) in dst.as_mut_slice().iter_mut().zip(&tmp) {
                *d = T::of_f32(*s);
            }
        }
        let last = if b.last_action.is_empty() { &b.action } else { &b.last_action };
        for (dst, src) in [(&mut self.aprev, &b.prev_action), (&mut self.act, &b.action), (&mut self.alast, last)] {
            ensure(dst, ad, n);
            for (d, s) in dst.as_mut_slice().iter_mut().zip(src) {
                *d = T::of_f32(*s);
            }
        }
        self.reward = b.reward.iter().map(|r| T::of_f32(*r)).collect();
        self.weight = b.weight.iter().map(|w| T::of_f32(*w)).collect();
        self.actor_weight = b.actor_weight.iter().map(|w| T::of_f32(*w)).collect();
        let gamma = self.cfg.gamma;
        self.bootstrap = (0..n)
            .map(|k| {
                let h = b.horizon.get(k).map_or(1, |h| i32::from(*h));
                T::f(gamma.powi(h)) * (T::one() - T::of_f32(b.done[k]))
            })
            .collect();
    }

    /// One full update on a batch: critic (and encoder), then actor, then targets.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        crate::kernels::flush_denormals();
        self.load_batch(b);
        let mut st = self.critic_step_grads();
        let clip_norm = {
            let ps = Self::critic_group_of(&mut self.critic, &mut self.critic2, &mut self.encoder);
            self.opt_critic.step(ps)
        };
        st.critic_grad_norm = clip_norm.to_f32();
        // Keyed by the update count, so a resumed learner keeps the same phase.
        if self.updates % u64::from(self.cfg.policy_delay.max(1)) == 0 {
            let (la, sm) = self.actor_step_grads();
            let norm = self.opt_actor.step(self.actor.params_mut()).to_f32();
            self.last_actor = [la.to_f32(), sm.to_f32(), norm];
            self.soft_update();
        }
        // A delayed update reports the actor's figures of its last step.
        [st.actor_loss, st.smooth, st.actor_grad_norm] = self.last_actor;
        self.updates += 1;
        st
    }

    /// TD targets y = r + gamma^h (1 - done) Q'(z'^, mu'(z'^)) (eq. 6, where h = 1; h
    /// steps with n-step returns), z'^ from the target encoder with the action before
    /// z' as its previous action (a_t when h = 1). With
    /// `target_noise` the target action carries clipped noise; with `twin_critic` Q'
    /// is the smaller of the two target critics.
    fn targets(&mut self) -> &DMatrix<T> {
        let n = self.reward.len();
        let z2 = match &mut self.encoder_t {
            Some(enc) => enc.forward(&self.e2, &self.alast),
            None => &self.e2,
        };
        let mu2 = self.actor_t.forward(z2);
        ensure(&mut self.a2, mu2.nrows(), mu2.ncols());
        self.a2.copy_from(mu2);
        if self.cfg.target_noise > 0.0 {
            // Noise keyed by (update, element): deterministic, and a resumed learner
            // draws the same noise without any RNG state in its checkpoint.
            let (sigma, clip) = (self.cfg.target_noise, self.cfg.target_noise_clip);
            let key = crate::noise::splitmix(self.updates ^ 0x7461_7267_6574);
            for (i, a) in self.a2.as_mut_slice().iter_mut().enumerate() {
                let eps = (sigma * crate::noise::hashed_normal(key.wrapping_add(i as u64))).clamp(-clip, clip);
                *a = (*a + T::f(eps)).clamp(-T::one(), T::one());
            }
        }
        let q2 = self.critic_t.forward(z2, &self.a2);
        ensure(&mut self.y, 1, n);
        for k in 0..n {
            self.y[k] = q2[k];
        }
        if let Some(c2) = &mut self.critic2_t {
            let q2b = c2.forward(z2, &self.a2);
            for k in 0..n {
                if q2b[k] < self.y[k] {
                    self.y[k] = q2b[k];
                }
            }
        }
        for k in 0..n {
            self.y[k] = self.reward[k] + self.bootstrap[k] * self.y[k];
        }
        &self.y
    }

    /// Critic loss L = mean (Q - y)^2 + lambda1 mean ||z^||_1 (plus mean (Q2 - y)^2
    /// with the twin), with its gradients in the critics' and the encoder's params.
    /// With importance weights w, each (Q - y)^2 is w_k (Q - y)^2. Keeps z^ for the
    /// actor step and |Q - y| for priorities.
    pub fn critic_step_grads(&mut self) -> UpdateStats {
        self.targets();
        let n = self.reward.len();
        let nf = T::f(n as f64);
        let l1 = T::f(self.cfg.lambda1);
        // Backward passes write (not add) gradients: no zeroing needed.
        let z = match &mut self.encoder {
            Some(enc) => enc.forward(&self.e, &self.aprev),
            None => &self.e,
        };
        ensure(&mut self.z, z.nrows(), z.ncols());
        self.z.copy_from(z);
        let q = self.critic.forward(&self.z, &self.act);
        ensure(&mut self.dq, 1, n);
        let (mut loss, mut qm, mut ym) = (T::zero(), T::zero(), T::zero());
        // A weight of 1 multiplies exactly: unweighted batches keep their bits.
        let w = |k: usize| self.weight.get(k).copied().unwrap_or(T::one());
        self.td_abs.clear();
        for k in 0..n {
            let d = q[k] - self.y[k];
            let wd = w(k) * d;
            loss += wd * d;
            qm += q[k];
            ym += self.y[k];
            self.dq[k] = T::f(2.0) * wd / nf;
            self.td_abs.push(d.abs().to_f32());
        }
        let zl1 = self.z.as_slice().iter().map(|v| v.abs()).sum::<T>() / nf;
        let enc = self.encoder.is_some();
        let dz = self.critic.backward_latent(&self.dq, enc);
        if enc {
            ensure(&mut self.dz, dz.nrows(), n);
            self.dz.copy_from(dz);
        }
        if let Some(c2) = &mut self.critic2 {
            let q2 = c2.forward(&self.z, &self.act);
            ensure(&mut self.dq2, 1, n);
            for k in 0..n {
                let d = q2[k] - self.y[k];
                let wd = w(k) * d;
                loss += wd * d;
                self.dq2[k] = T::f(2.0) * wd / nf;
            }
            let dz2 = c2.backward_latent(&self.dq2, enc);
            if enc {
                self.dz += dz2;
            }
        }
        let total = loss / nf + l1 * zl1;
        if self.cfg.actor_trains_encoder && enc {
            let dza = self.actor_loss_latent_grad();
            self.dz += dza;
        }
        if let Some(enc) = &mut self.encoder {
            for (d, z) in self.dz.as_mut_slice().iter_mut().zip(self.z.as_slice().iter()) {
                let s = if *z > T::zero() { T::one() } else if *z < T::zero() { -T::one() } else { T::zero() };
                *d += l1 * s / nf;
            }
            enc.backward(&self.dz);
        }
        UpdateStats {
            critic_loss: total.to_f32(),
            q_mean: (qm / nf).to_f32(),
            target_mean: (ym / nf).to_f32(),
            z_l1: (zl1 / T::f(self.z.nrows() as f64)).to_f32(),
            ..Default::default()
        }
    }

    /// |Q - y| per transition of the last critic step (the first critic's).
    pub fn td_abs(&self) -> &[f32] {
        &self.td_abs
    }

    /// d/dz^ of the actor's loss -mean Q(z^, mu(z^)) + lambda2 mean ||mu(z^) - a_{t-1}||^2,
    /// through the critic's z^ input and through the actor. Weight gradients untouched.
    fn actor_loss_latent_grad(&mut self) -> DMatrix<T> {
        let n = self.reward.len();
        let nf = T::f(n as f64);
        let l2 = self.lambda2();
        let a = self.actor.forward(&self.z).clone();
        self.critic.forward(&self.z, &a);
        let mut dq = DMatrix::zeros(1, n);
        fill_q_grad(dq.as_mut_slice(), &self.actor_weight, nf);
        let g = self.critic.input_grads(&dq);
        let latent = self.z.nrows();
        let mut dz = g.rows(0, latent).into_owned();
        let mut da = g.rows(latent, a.nrows()).into_owned();
        add_smooth_grad(&mut da, &a, &self.aprev, &self.actor_weight, l2, nf);
        dz += self.actor.input_grad(&da);
        dz
    }

    /// Actor loss L = -mean Q(z^, mu(z^)) + lambda2 mean ||mu(z^) - a_{t-1}||^2 on the
    /// detached z^ of the critic step (eq. 8 and 13); gradients in the actor only.
    /// With actor importance weights w, each transition's term is weighed by w_k.
    /// Returns (loss, mean unweighted smoothness term).
    pub fn actor_step_grads(&mut self) -> (T, T) {
        let n = self.reward.len();
        let nf = T::f(n as f64);
        let l2 = self.lambda2();
        let a = self.actor.forward(&self.z).clone();
        let q = self.critic.forward(&self.z, &a);
        let qmean = q.as_slice().iter().enumerate().map(|(k, q)| weight(&self.actor_weight, k) * *q).sum::<T>() / nf;
        ensure(&mut self.dq, 1, n);
        fill_q_grad(self.dq.as_mut_slice(), &self.actor_weight, nf);
        let dqda = self.critic.action_grad(&self.dq);
        ensure(&mut self.da, dqda.nrows(), n);
        self.da.copy_from(dqda);
        let (smooth, smooth_w) = add_smooth_grad(&mut self.da, &a, &self.aprev, &self.actor_weight, l2, nf);
        self.actor.backward(&self.da);
        // The loss as weighted; the smoothness reported as measured, unweighted.
        (-qmean + l2 * (smooth_w / nf), smooth / nf)
    }

    /// Polyak averaging of all three target networks (tau of Table 4).
    pub fn soft_update(&mut self) {
        let tau = T::f(self.cfg.tau);
        if let (Some(t), Some(o)) = (&mut self.encoder_t, &self.encoder) {
            t.soft_update_from(o, tau);
        }
        self.actor_t.soft_update_from(&self.actor, tau);
        self.critic_t.soft_update_from(&self.critic, tau);
        if let (Some(t), Some(o)) = (&mut self.critic2_t, &self.critic2) {
            t.soft_update_from(o, tau);
        }
        if let Some((enc, actor)) = &mut self.deployed {
            let tau = T::f(self.cfg.deploy_tau);
            if let (Some(t), Some(o)) = (enc, &self.encoder) {
                t.soft_update_from(o, tau);
            }
            actor.soft_update_from(&self.actor, tau);
        }
    }

    /// Deterministic actions for a batch of normalised states (columns), given the
    /// previous actions (columns).
    pub fn act_normalized(&mut self, e: &DMatrix<T>, aprev: &DMatrix<T>) -> &DMatrix<T> {
        let z = match &mut self.encoder {
            Some(enc) => enc.forward(e, aprev),
            None => e,
        };
        self.actor.forward(z)
    }

    /// Every parameter group in export order: (prefix, params).
    pub fn groups(&self) -> Vec<(&'static str, Vec<&Param<T>>)> {
        let mut g = vec![];
        if let Some(e) = &self.encoder {
            g.push(("", e.params()));
        }
        g.push(("", self.actor.params()));
        g.push(("", self.critic.params()));
        if let Some(c) = &self.critic2 {
            g.push(("", c.params()));
        }
        if let Some(e) = &self.encoder_t {
            g.push(("target.", e.params()));
        }
        g.push(("target.", self.actor_t.params()));
        g.push(("target.", self.critic_t.params()));
        if let Some(c) = &self.critic2_t {
            g.push(("target.", c.params()));
        }
        if let Some((enc, actor)) = &self.deployed {
            if let Some(e) = enc {
                g.push(("deployed.", e.params()));
            }
            g.push(("deployed.", actor.params()));
        }
        g
    }

    pub fn groups_mut(&mut self) -> Vec<(&'static str, Vec<&mut Param<T>>)> {
        let mut g = vec![];
        if let Some(e) = &mut self.encoder {
            g.push(("", e.params_mut()));
        }
        g.push(("", self.actor.params_mut()));
        g.push(("", self.critic.params_mut()));
        if let Some(c) = &mut self.critic2 {
            g.push(("", c.params_mut()));
        }
        if let Some(e) = &mut self.encoder_t {
            g.push(("target.", e.params_mut()));
        }
        g.push(("target.", self.actor_t.params_mut()));
        g.push(("target.", self.critic_t.params_mut()));
        if let Some(c) = &mut self.critic2_t {
            g.push(("target.", c.params_mut()));
        }
        if let Some((enc, actor)) = &mut self.deployed {
            if let Some(e) = enc {
                g.push(("deployed.", e.params_mut()));
            }
            g.push(("deployed.", actor.params_mut()));
        }
        g
    }
}

/// Transition k's importance weight in the actor's loss; an empty list weighs 1 each.
/// A weight of 1 multiplies exactly, so unweighted batches keep their bits.
fn weight<T: Real>(w: &[T], k: usize) -> T {
    w.get(k).copied().unwrap_or(T::one())
}

/// d/dQ_k of the actor's -mean_k w_k Q_k, into a row of n.
fn fill_q_grad<T: Real>(dq: &mut [T], w: &[T], nf: T) {
    for (k, d) in dq.iter_mut().enumerate() {
        *d = -weight(w, k) / nf;
    }
}

/// Adds d/da of lambda2 mean_k w_k ||a_k - p_k||^2 to `da` (one column per
/// transition) and returns the sums of ||a_k - p_k||^2, unweighted and weighted.
fn add_smooth_grad<T: Real>(da: &mut DMatrix<T>, a: &DMatrix<T>, prev: &DMatrix<T>, w: &[T], l2: T, nf: T) -> (T, T) {
    let ad = da.nrows();
    let (mut smooth, mut smooth_w) = (T::zero(), T::zero());
    for (i, ((d, a), p)) in da.as_mut_slice().iter_mut().zip(a.as_slice().iter()).zip(prev.as_slice().iter()).enumerate() {
        let (diff, wk) = (*a - *p, weight(w, i / ad));
        smooth += diff * diff;
        smooth_w += wk * diff * diff;
        *d += T::f(2.0) * l2 * wk * diff / nf;
    }
    (smooth, smooth_w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arch::Variant;
    use crate::gradcheck::numeric;
    use crate::obs::ObsConfig;
    use rand::{RngExt, SeedableRng};

    fn small(variant: Variant) -> Arch {
        Arch { variant, obs: ObsConfig { sectors: 1, ..Default::default() }, adim: 2, latent: 5, hidden: 7, alpha: 0.5, beta: 0.3, ppo_encoder: false }
    }

    pub(crate) fn batch(arch: &Arch, n: usize, seed: u64) -> Batch {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let zd = arch.zdim();
        let mut v = |k: usize, lo: f32, hi: f32| -> Vec<f32> { (0..k).map(|_| rng.random_range(lo..hi)).collect() };
        Batch {
            obs_dim: zd,
            act_dim: 2,
            obs: v(n * zd, -3.0, 3.0),
            next_obs: v(n * zd, -3.0, 3.0),
            action: v(n * 2, -1.0, 1.0),
            prev_action: v(n * 2, -1.0, 1.0),
            reward: v(n, -1.0, 1.0),
            done: (0..n).map(|k| (k % 3 == 0) as u8 as f32).collect(),
            ..Default::default()
        }
    }

    /// Scales the last layers up so that tanh and the critic are far from linear.
    fn sharpen(d: &mut Ddpg<f64>) {
        for v in d.actor.body.layers[2].w.value.iter_mut() {
            *v *= 200.0;
        }
        for v in d.critic.body.layers[2].w.value.iter_mut() {
            *v *= 100.0;
        }
        if let Some(c) = &mut d.critic2 {
            for v in c.body.layers[2].w.value.iter_mut() {
                *v *= 80.0;
            }
        }
        d.critic_t.copy_from(&d.critic);
        if let (Some(t), Some(c)) = (&mut d.critic2_t, &d.critic2) {
            t.copy_from(c);
        }
        d.actor_t.copy_from(&d.actor);
    }

    fn group<'a>(dd: &'a Ddpg<f64>, which: &str) -> Vec<&'a Param<f64>> {
        if which == "critic" { dd.critic_group() } else { dd.actor.params() }
    }

    fn pick(dd: &Ddpg<f64>, which: &str) -> Vec<DMatrix<f64>> {
        group(dd, which).iter().map(|p| p.value.clone()).collect()
    }

    fn grads(dd: &Ddpg<f64>, which: &str) -> Vec<DMatrix<f64>> {
        group(dd, which).iter().map(|p| p.grad.clone()).collect()
    }

    fn check_group(d: &Ddpg<f64>, which: &str, loss: &dyn Fn(&mut Ddpg<f64>) -> f64) -> f64 {
        let mut worst = 0.0f64;
        for (k, (v, g)) in pick(d, which).iter().zip(grads(d, which)).enumerate() {
            let num = numeric(v, 1e-6, |x| {
                let mut dd = d.clone();
                {
                    let mut ps: Vec<&mut Param<f64>> = if which == "critic" { dd.critic_group_mut() } else { dd.actor.params_mut() };
                    ps[k].value.copy_from(x);
                }
                loss(&mut dd)
            });
            worst = worst.max(crate::gradcheck::max_rel_err(&g, &num));
        }
        worst
    }

    /// Importance weights scale each transition's squared TD error in the loss and in
    /// its gradient; weights of 1 give the unweighted update bit for bit; |Q - y| is
    /// the first critic's.
    #[test]
    fn weighted_critic_loss_matches_finite_differences() {
        for twin_critic in [false, true] {
            let arch = small(Variant::Full);
            let cfg = DdpgConfig { lambda1: 0.05, twin_critic, target_noise: 0.0, ..Default::default() };
            let mut d = Ddpg::<f64>::new(arch.clone(), cfg, 3);
            sharpen(&mut d);
            d.learn_normalizer = false;
            let mut b = batch(&arch, 9, 4);
            d.load_batch(&b);
            let plain = d.clone();
            b.weight = (0..9).map(|k| 0.1 + 0.2 * k as f32).collect();
            d.load_batch(&b);
            d.critic_step_grads();
            let exact = |dd: &mut Ddpg<f64>| -> f64 {
                dd.targets();
                let z = dd.encoder.as_mut().unwrap().forward(&dd.e, &dd.aprev).clone();
                let q = dd.critic.forward(&z, &dd.act).clone();
                let n = q.len() as f64;
                let w = dd.weight.clone();
                let wsq = |q: &DMatrix<f64>, y: &DMatrix<f64>| q.iter().zip(y.iter()).zip(&w).map(|((a, b), w)| w * (a - b).powi(2)).sum::<f64>() / n;
                let mut l = wsq(&q, &dd.y);
                if let Some(c) = &mut dd.critic2 {
                    let q2 = c.forward(&z, &dd.act).clone();
                    l += wsq(&q2, &dd.y);
                }
                l + dd.cfg.lambda1 * z.iter().map(|v| v.abs()).sum::<f64>() / n
            };
            let err = check_group(&d, "critic", &exact);
            assert!(err < 1e-5, "twin {twin_critic}: weighted critic loss gradient error {err}");
            let mut dd = d.clone();
            dd.targets();
            let z = dd.encoder.as_mut().unwrap().forward(&dd.e, &dd.aprev).clone();
            let q = dd.critic.forward(&z, &dd.act).clone();
            for k in 0..9 {
                assert!((d.td_abs()[k] as f64 - (q[k] - dd.y[k]).abs()).abs() < 1e-5, "td {k}");
            }
            // Weights of 1 are the unweighted update.
            let mut ones = plain.clone();
            ones.weight = vec![1.0; 9];
            let mut none = plain.clone();
            let (a, c) = (ones.critic_step_grads(), none.critic_step_grads());
            assert_eq!(a, c);
            assert_eq!(grads(&ones, "critic"), grads(&none, "critic"));
            assert_ne!(grads(&d, "critic"), grads(&none, "critic"), "the weights change the gradient");
        }
    }

    /// Actor importance weights scale each transition's -Q and smoothness term in the
    /// actor's loss and gradient, and in the encoder's share of it when the actor
    /// trains the encoder; weights of 1 give the unweighted step bit for bit.
    #[test]
    fn weighted_actor_loss_matches_finite_differences() {
        let arch = small(Variant::Full);
        let cfg = DdpgConfig { lambda1: 0.05, lambda2: 0.3, target_noise: 0.0, ..Default::default() };
        let mut d = Ddpg::<f64>::new(arch.clone(), cfg, 3);
        sharpen(&mut d);
        d.learn_normalizer = false;
        let mut b = batch(&arch, 9, 4);
        d.load_batch(&b);
        d.critic_step_grads();
        let plain = d.clone();
        b.actor_weight = (0..9).map(|k| 0.2 + 0.2 * k as f32).collect();
        d.load_batch(&b);
        d.critic_step_grads();
        // Independent of actor_step_grads: the weighted loss from forward passes alone.
        let exact = |dd: &mut Ddpg<f64>| -> f64 {
            let z = dd.z.clone();
            let n = z.ncols() as f64;
            let w = dd.actor_weight.clone();
            let a = dd.actor.forward(&z).clone();
            let q = dd.critic.forward(&z, &a).clone();
            let ad = a.nrows();
            let smooth: f64 = a.iter().zip(dd.aprev.iter()).enumerate().map(|(i, (x, p))| w[i / ad] * (x - p).powi(2)).sum();
            -q.iter().zip(&w).map(|(q, w)| w * q).sum::<f64>() / n + dd.cfg.lambda2 * smooth / n
        };
        let (loss, _) = d.actor_step_grads();
        assert!((loss - exact(&mut d.clone())).abs() < 1e-9, "the reported loss is the weighted one");
        let err = check_group(&d, "actor", &exact);
        assert!(err < 1e-5, "weighted actor loss gradient error {err}");
        let mut none = plain.clone();
        none.actor_step_grads();
        assert_ne!(grads(&d, "actor"), grads(&none, "actor"), "the weights change the gradient");
        let mut ones = plain.clone();
        ones.actor_weight = vec![1.0; 9];
        assert_eq!(ones.actor_step_grads(), none.clone().actor_step_grads());
        assert_eq!(grads(&ones, "actor"), grads(&none, "actor"));
        // The actor's share of the encoder's gradient, weighted the same way.
        let mut enc = d.clone();
        enc.cfg.actor_trains_encoder = true;
        let latent = enc.actor_loss_latent_grad();
        let num = numeric(&enc.z.clone(), 1e-6, |x| {
            let mut dd = enc.clone();
            dd.z.copy_from(x);
            exact(&mut dd)
        });
        let err = crate::gradcheck::max_rel_err(&latent, &num);
        assert!(err < 1e-5, "weighted actor loss latent gradient error {err}");
    }

    #[test]
    fn full_losses_match_finite_differences() {
        let single = DdpgConfig { lambda1: 0.05, lambda2: 0.3, twin_critic: false, target_noise: 0.0, ..Default::default() };
        let twin = DdpgConfig { lambda1: 0.05, lambda2: 0.3, ..Default::default() };
        let cases = [Variant::Full, Variant::NoDr, Variant::NoGate, Variant::NoSmooth].into_iter().flat_map(|v| [(v, single.clone()), (v, twin.clone())]);
        for (variant, cfg) in cases {
            let arch = small(variant);
            let mut d = Ddpg::<f64>::new(arch.clone(), cfg, 3);
            sharpen(&mut d);
            let b = batch(&arch, 9, 4);
            d.load_batch(&b);
            d.learn_normalizer = false;
            let st = d.critic_step_grads();
            let critic_loss = |dd: &mut Ddpg<f64>| dd.critic_step_grads().critic_loss as f64;
            // Exact f64 loss (the stats are f32): recompute here.
            let exact = |dd: &mut Ddpg<f64>| -> f64 {
                dd.targets();
                let z = match &mut dd.encoder { Some(e) => e.forward(&dd.e, &dd.aprev).clone(), None => dd.e.clone() };
                let q = dd.critic.forward(&z, &dd.act).clone();
                let n = q.len() as f64;
                let mut l = q.iter().zip(dd.y.iter()).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n;
                if let Some(c) = &mut dd.critic2 {
                    let q2 = c.forward(&z, &dd.act).clone();
                    l += q2.iter().zip(dd.y.iter()).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n;
                }
                l + dd.cfg.lambda1 * z.iter().map(|v| v.abs()).sum::<f64>() / n
            };
            assert!((critic_loss(&mut d.clone()) - exact(&mut d.clone())).abs() < 1e-4 * (1.0 + st.critic_loss.abs() as f64));
            let err = check_group(&d, "critic", &exact);
            assert!(err < 1e-5, "{variant:?} twin {} critic+encoder loss gradient error {err}", d.cfg.twin_critic);
            d.actor_step_grads();
            let actor_exact = |dd: &mut Ddpg<f64>| dd.actor_step_grads().0;
            let err = check_group(&d, "actor", &actor_exact);
            assert!(err < 1e-5, "{variant:?} actor loss gradient error {err}");
        }
    }

    #[test]
    fn twin_target_is_the_smaller_critic_and_noise_is_clipped() {
        let arch = small(Variant::Full);
        let b = batch(&arch, 12, 8);
        let plain = DdpgConfig { target_noise: 0.0, ..Default::default() };
        let mut d = Ddpg::<f64>::new(arch.clone(), plain.clone(), 2);
        sharpen(&mut d);
        d.learn_normalizer = false;
        d.load_batch(&b);
        let y = d.targets().clone();
        // The same learner with either target critic alone.
        let mut one = d.clone();
        one.critic2_t = None;
        let y1 = one.targets().clone();
        let mut other = d.clone();
        other.critic_t = other.critic2_t.clone().unwrap();
        other.critic2_t = None;
        let y2 = other.targets().clone();
        for k in 0..12 {
            assert_eq!(y[k], y1[k].min(y2[k]), "column {k}");
        }
        assert!((0..12).any(|k| y1[k] != y2[k]), "the twins start different");
        // Noise moves the target action by at most the clip, within the bounds.
        let mut noisy = d.clone();
        noisy.cfg.target_noise = 10.0;
        noisy.cfg.target_noise_clip = 0.05;
        noisy.targets();
        let mut clean = d.clone();
        clean.targets();
        let moved = (&noisy.a2 - &clean.a2).abs().max();
        assert!(moved > 0.0 && moved <= 0.05 + 1e-12, "{moved}");
        assert!(noisy.a2.iter().all(|a| a.abs() <= 1.0));
    }

    /// A transition of horizon h bootstraps as a one-step one would with gamma^h, with
    /// the action before its next state beside that state in the target encoder.
    #[test]
    fn a_horizon_bootstraps_gamma_to_its_power_from_the_last_action() {
        let arch = small(Variant::Full);
        let n = 60;
        let mut b = batch(&arch, n, 4);
        b.horizon = (0..n).map(|k| (k % 3 + 1) as u8).collect();
        b.last_action = batch(&arch, n, 5).action;
        let cfg = |gamma| DdpgConfig { gamma, target_noise: 0.0, ..Default::default() };
        let mut d = Ddpg::<f64>::new(arch.clone(), cfg(0.9), 3);
        d.load_batch(&b);
        let y = d.targets().clone();
        let one_step = Batch { action: b.last_action.clone(), horizon: vec![], last_action: vec![], ..b.clone() };
        for h in 1..=3 {
            let mut e = Ddpg::<f64>::new(arch.clone(), cfg(0.9f64.powi(h)), 3);
            e.load_batch(&one_step);
            let want = e.targets().clone();
            for k in (0..n).filter(|k| k % 3 + 1 == h as usize) {
                assert_eq!(y[k], want[k], "transition {k}, horizon {h}");
            }
        }
        // And a horizon changes the target at all: the one-step reading of the batch differs.
        let mut f = Ddpg::<f64>::new(arch.clone(), cfg(0.9), 3);
        f.load_batch(&Batch { horizon: vec![], ..b.clone() });
        let flat = f.targets().clone();
        assert!((0..n).filter(|k| k % 3 > 0 && b.done[*k] == 0.0).all(|k| flat[k] != y[k]));
    }

    #[test]
    fn joint_loss_gradient_reaches_the_encoder() {
        for variant in [Variant::Full, Variant::NoGate, Variant::NoSmooth] {
            let arch = small(variant);
            let cfg = DdpgConfig { lambda1: 0.05, lambda2: 0.3, actor_trains_encoder: true, ..Default::default() };
            let mut d = Ddpg::<f64>::new(arch.clone(), cfg, 3);
            sharpen(&mut d);
            d.load_batch(&batch(&arch, 9, 4));
            d.learn_normalizer = false;
            let mut detached = d.clone();
            detached.cfg.actor_trains_encoder = false;
            d.critic_step_grads();
            detached.critic_step_grads();
            // The critics still learn from the TD loss alone.
            let cg = |dd: &Ddpg<f64>| dd.critic.params().iter().chain(dd.critic2.as_ref().unwrap().params().iter()).map(|p| p.grad.clone()).collect::<Vec<_>>();
            assert_eq!(cg(&d), cg(&detached), "{variant:?}: the actor's loss must not train the critics");
            // The encoder: d/dtheta of TD + L1 + the actor's loss, z^ not detached.
            let total = |dd: &mut Ddpg<f64>| -> f64 {
                dd.targets();
                let z = dd.encoder.as_mut().unwrap().forward(&dd.e, &dd.aprev).clone();
                let n = z.ncols() as f64;
                let q = dd.critic.forward(&z, &dd.act).clone();
                let q2 = dd.critic2.as_mut().unwrap().forward(&z, &dd.act).clone();
                let td = q.iter().chain(q2.iter()).zip(dd.y.iter().chain(dd.y.iter())).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n;
                let l1 = dd.cfg.lambda1 * z.iter().map(|v| v.abs()).sum::<f64>() / n;
                let a = dd.actor.forward(&z).clone();
                let qa = dd.critic.forward(&z, &a).clone();
                let l2 = if Design::of(&dd.arch).smooth { dd.cfg.lambda2 } else { 0.0 };
                let smooth = a.iter().zip(dd.aprev.iter()).map(|(x, p)| (x - p).powi(2)).sum::<f64>() / n;
                td + l1 - qa.sum() / n + l2 * smooth
            };
            let enc_grads: Vec<DMatrix<f64>> = d.encoder.as_ref().unwrap().params().iter().map(|p| p.grad.clone()).collect();
            let detached_grads: Vec<DMatrix<f64>> = detached.encoder.as_ref().unwrap().params().iter().map(|p| p.grad.clone()).collect();
            assert_ne!(enc_grads, detached_grads, "{variant:?}: the actor's loss reaches the encoder");
            for (k, g) in enc_grads.iter().enumerate() {
                let v = d.encoder.as_ref().unwrap().params()[k].value.clone();
                let num = numeric(&v, 1e-6, |x| {
                    let mut dd = d.clone();
                    dd.encoder.as_mut().unwrap().params_mut()[k].value.copy_from(x);
                    total(&mut dd)
                });
                let err = crate::gradcheck::max_rel_err(g, &num);
                assert!(err < 1e-5, "{variant:?} encoder param {k}: joint-loss gradient error {err}");
            }
        }
    }

    #[test]
    fn actor_step_leaves_the_encoder_alone() {
        for critic_norm in [false, true] {
            actor_step_leaves_the_encoder_alone_with(DdpgConfig { critic_norm, ..Default::default() });
        }
    }

    fn actor_step_leaves_the_encoder_alone_with(cfg: DdpgConfig) {
        let arch = small(Variant::Full);
        let mut d = Ddpg::<f64>::new(arch.clone(), cfg, 1);
        d.load_batch(&batch(&arch, 16, 2));
        d.critic_step_grads();
        let enc_grads: Vec<DMatrix<f64>> = d.encoder.as_ref().unwrap().params().iter().map(|p| p.grad.clone()).collect();
        let critic_grads: Vec<DMatrix<f64>> = d.critic.params().iter().map(|p| p.grad.clone()).collect();
        assert!(enc_grads.iter().any(|g| g.abs().max() > 0.0), "the critic loss trains the encoder");
        d.actor_step_grads();
        let after: Vec<DMatrix<f64>> = d.encoder.as_ref().unwrap().params().iter().map(|p| p.grad.clone()).collect();
        assert_eq!(enc_grads, after, "the actor loss must not reach the encoder");
        let critic_after: Vec<DMatrix<f64>> = d.critic.params().iter().map(|p| p.grad.clone()).collect();
        assert_eq!(critic_grads, critic_after, "the actor loss must not train the critic");
    }

    #[test]
    fn updates_are_deterministic_and_move_targets_slowly() {
        let arch = small(Variant::Full);
        let b = batch(&arch, 32, 7);
        let run = || {
            let mut d = Ddpg::<f32>::new(arch.clone(), DdpgConfig::default(), 5);
            for _ in 0..20 {
                d.update(&b);
            }
            d
        };
        let (a, c) = (run(), run());
        assert_eq!(a.actor.params()[0].value, c.actor.params()[0].value);
        let online = &a.critic.params()[0].value;
        let target = &a.critic_t.params()[0].value;
        let init = Ddpg::<f32>::new(arch, DdpgConfig::default(), 5);
        let start = &init.critic.params()[0].value;
        // After 20 soft updates at tau = 0.005 the target moved about 10% of the way.
        let moved = (target - start).norm() / (online - start).norm();
        assert!(moved > 0.02 && moved < 0.2, "{moved}");
    }

    #[test]
    fn a_policy_delay_of_two_steps_the_actor_and_the_averages_on_every_second_update() {
        let arch = small(Variant::Full);
        let b = batch(&arch, 32, 7);
        let cfg = DdpgConfig { policy_delay: 2, ..Default::default() };
        let mut d = Ddpg::<f32>::new(arch, cfg, 5);
        let snap = |d: &Ddpg<f32>| (pick32(d.actor.params()), pick32(d.actor_t.params()), pick32(d.critic_t.params()), pick32(d.deployed.as_ref().unwrap().1.params()), pick32(d.critic.params()));
        for k in 0..6 {
            let before = snap(&d);
            let st = d.update(&b);
            let after = snap(&d);
            assert_ne!(before.4, after.4, "update {k}: the critic steps on every update");
            let stepped = k % 2 == 0;
            for (what, x, y) in [("actor", &before.0, &after.0), ("target actor", &before.1, &after.1), ("target critic", &before.2, &after.2), ("deployed actor", &before.3, &after.3)] {
                assert_eq!(x != y, stepped, "update {k}: the {what} steps only on even updates");
            }
            assert!(st.actor_grad_norm > 0.0, "update {k}: the actor's last figures are reported");
        }
    }

    fn pick32(ps: Vec<&Param<f32>>) -> Vec<DMatrix<f32>> {
        ps.iter().map(|p| p.value.clone()).collect()
    }
}
