//! Proof of learning without the simulator: DDPG (`full`) and PPO each solve a small
//! continuous-control task within a bounded number of updates.
//!
//! The task: a point robot in the unit square reaches a random goal. Actions are
//! velocity increments (like the navigation task), 0.1 s steps, at most 80 steps.
//! Reward: 10 per unit of distance gained, -0.01 per step, +5 on arrival (within 0.05).
//! A policy that does nothing scores about -0.8; heading straight for the goal at full
//! acceleration scores about 10 x distance + 4 (about 10 on average).
//!
//! Run in the release profile (`cargo test --release`): debug builds are too slow.

use navrl_policy::obs::ObsConfig;
use navrl_policy::{Arch, Batch, Ddpg, DdpgConfig, Policy, Ppo, PpoConfig, Variant};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

const SD: usize = 15;

struct Point {
    p: [f32; 2],
    v: [f32; 2],
    g: [f32; 2],
    prev: [f32; 2],
    last: Vec<f32>,
    t: u32,
}

impl Point {
    fn new(rng: &mut Pcg64Mcg) -> Point {
        let mut r = || rng.random_range(-1.0f32..1.0);
        let mut pt = Point { p: [r(), r()], v: [0.0; 2], g: [r(), r()], prev: [0.0; 2], last: vec![], t: 0 };
        pt.last = pt.raw();
        pt
    }

    fn dist(&self) -> f32 {
        ((self.g[0] - self.p[0]).powi(2) + (self.g[1] - self.p[1]).powi(2)).sqrt()
    }

    /// The navigation state's slots, filled with the point robot's quantities.
    fn raw(&self) -> Vec<f32> {
        let (dx, dy) = (self.g[0] - self.p[0], self.g[1] - self.p[1]);
        let mut s = vec![0.0; SD];
        s[0] = self.p[0];
        s[1] = self.p[1];
        s[2] = dx;
        s[3] = dy;
        s[4] = self.dist();
        s[7] = self.v[0];
        s[8] = self.v[1];
        s[13] = self.prev[0];
        s[14] = self.prev[1];
        s
    }

    fn obs(&self, cur: &[f32]) -> Vec<f32> {
        [cur, &self.last[..]].concat()
    }

    /// Returns (reward, terminal, truncated).
    fn step(&mut self, a: [f32; 2]) -> (f32, bool, bool) {
        let d0 = self.dist();
        for i in 0..2 {
            let a = a[i].clamp(-1.0, 1.0);
            self.v[i] = (self.v[i] + 0.25 * a).clamp(-0.6, 0.6);
            self.p[i] = (self.p[i] + 0.1 * self.v[i]).clamp(-1.2, 1.2);
            self.prev[i] = a;
        }
        self.t += 1;
        let d1 = self.dist();
        let arrived = d1 < 0.05;
        (10.0 * (d0 - d1) - 0.01 + if arrived { 5.0 } else { 0.0 }, arrived, self.t >= 80)
    }
}

fn arch(variant: Variant) -> Arch {
    Arch { variant, obs: ObsConfig { sectors: 0, ..Default::default() }, latent: 16, hidden: 64, ..Arch::default() }
}

/// Mean return and success rate of the deterministic policy over 50 fixed episodes.
fn evaluate(policy: &mut Policy) -> (f32, f32) {
    let mut rng = Pcg64Mcg::seed_from_u64(777);
    let (mut total, mut wins) = (0.0, 0);
    for _ in 0..50 {
        let mut env = Point::new(&mut rng);
        loop {
            let cur = env.raw();
            let a = policy.decide(&env.obs(&cur), env.prev);
            env.last = cur;
            let (r, done, trunc) = env.step(a);
            total += r;
            if done {
                wins += 1;
            }
            if done || trunc {
                break;
            }
        }
    }
    (total / 50.0, wins as f32 / 50.0)
}

#[derive(Default)]
struct Buffer {
    obs: Vec<f32>,
    next: Vec<f32>,
    act: Vec<f32>,
    prev: Vec<f32>,
    rew: Vec<f32>,
    done: Vec<f32>,
}

#[test]
fn ddpg_full_solves_the_point_robot() {
    let a = arch(Variant::Full);
    let zd = a.zdim();
    // deploy_tau 0: evaluate the target networks; the slow deployed average (about 5,000
    // updates) would lag a run this short by an eighth of its length.
    let mut ddpg = Ddpg::<f32>::new(a.clone(), DdpgConfig { lambda2: 0.01, deploy_tau: 0.0, ..Default::default() }, 1);
    let mut rng = Pcg64Mcg::seed_from_u64(5);
    let mut buf = Buffer::default();
    let mut env = Point::new(&mut rng);
    let mut policy: Option<Policy> = None;
    let (mut best, mut solved_at) = ((f32::MIN, 0.0), None);
    for step in 0..40_000u32 {
        let cur = env.raw();
        let obs = env.obs(&cur);
        let prev = env.prev;
        let mut act = match &mut policy {
            Some(p) if step > 1000 => p.decide(&obs, prev),
            _ => [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
        };
        for x in act.iter_mut() {
            let n: f32 = StandardNormal.sample(&mut rng);
            *x = (*x + 0.3 * n).clamp(-1.0, 1.0);
        }
        env.last = cur.clone();
        let (r, done, trunc) = env.step(act);
        let next = env.obs(&env.raw());
        buf.obs.extend(&obs);
        buf.next.extend(&next);
        buf.act.extend(act);
        buf.prev.extend(prev);
        buf.rew.push(r);
        buf.done.push(done as u8 as f32);
        if done || trunc {
            env = Point::new(&mut rng);
        }
        if step >= 1000 {
            let n = buf.rew.len();
            let idx: Vec<usize> = (0..256).map(|_| rng.random_range(0..n)).collect();
            let pick = |v: &[f32], w: usize| idx.iter().flat_map(|&i| v[i * w..(i + 1) * w].iter().copied()).collect::<Vec<_>>();
            let b = Batch { obs_dim: zd, act_dim: 2, obs: pick(&buf.obs, zd), next_obs: pick(&buf.next, zd), action: pick(&buf.act, 2), prev_action: pick(&buf.prev, 2), reward: pick(&buf.rew, 1), done: pick(&buf.done, 1), ..Default::default() };
            ddpg.update(&b);
        }
        if step >= 1000 && step % 250 == 0 {
            policy = Some(Policy::from_bundle(&ddpg.export_policy(step as u64), Some(&a)).unwrap());
        }
        if step >= 1000 && step % 2000 == 0 {
            let (ret, succ) = evaluate(policy.as_mut().unwrap());
            eprintln!("ddpg step {step}: eval return {ret:.2} success {succ:.2}");
            if ret > best.0 {
                best = (ret, succ);
            }
            if ret >= 8.0 && succ >= 0.9 {
                solved_at = Some(ddpg.updates);
                break;
            }
        }
    }
    let updates = solved_at.unwrap_or_else(|| panic!("DDPG did not reach return 8 with 90% success in 39,000 updates; best {best:?}"));
    eprintln!("DDPG (full) solved the point robot in {updates} updates: return {:.2}, success {:.2}", best.0, best.1);
}

#[test]
fn ppo_solves_the_point_robot() {
    let a = arch(Variant::Ppo);
    let zd = a.zdim();
    let mut ppo = Ppo::<f32>::new(a.clone(), PpoConfig { rollout: 4096, lr: 1e-3, ..Default::default() }, 2);
    let mut rng = Pcg64Mcg::seed_from_u64(9);
    let envs = 16;
    let mut pool: Vec<Point> = (0..envs).map(|_| Point::new(&mut rng)).collect();
    let mut steps = vec![0u64; envs];
    let mut best = (f32::MIN, 0.0);
    for update in 0..150u64 {
        let mut policy = Policy::from_bundle(&ppo.export_policy(update), Some(&a)).unwrap();
        let mut b = Batch { obs_dim: zd, act_dim: 2, ..Default::default() };
        while b.reward.len() < 4096 {
            for (k, env) in pool.iter_mut().enumerate() {
                let cur = env.raw();
                let obs = env.obs(&cur);
                let prev = env.prev;
                let mut act = [0.0f32; 2];
                let mut lp = [0.0f32; 1];
                policy.sample(&obs, &prev, &mut act, &mut lp, &mut rng);
                env.last = cur;
                let (r, done, trunc) = env.step(act);
                b.obs.extend(&obs);
                b.next_obs.extend(env.obs(&env.raw()));
                b.action.extend(act);
                b.prev_action.extend(prev);
                b.reward.push(r);
                b.done.push(done as u8 as f32);
                b.truncated.push(trunc as u8 as f32);
                b.logp.push(lp[0]);
                b.stream.push(k as u64);
                b.seq.push(steps[k]);
                steps[k] += 1;
                if done || trunc {
                    *env = Point::new(&mut rng);
                    steps[k] += 1; // a gap: the next episode does not continue this one
                }
            }
        }
        ppo.update(&b);
        if update % 5 == 4 {
            let mut p = Policy::from_bundle(&ppo.export_policy(update), Some(&a)).unwrap();
            let (ret, succ) = evaluate(&mut p);
            eprintln!("ppo update {update}: eval return {ret:.2} success {succ:.2}");
            if ret > best.0 {
                best = (ret, succ);
            }
            if ret >= 8.0 && succ >= 0.9 {
                eprintln!("PPO solved the point robot in {} updates: return {ret:.2}, success {succ:.2}", update + 1);
                return;
            }
        }
    }
    panic!("PPO did not reach return 8 with 90% success in 150 updates; best {best:?}");
}
