//! Generalised advantage estimation over transitions that arrive keyed, not ordered.
//!
//! Transitions are grouped by `stream` (one per worker, epoch and environment slot)
//! and ordered by `seq`. A transition continues into the next one of its stream only
//! if that one has the following sequence number and the episode neither ended nor
//! was truncated; otherwise the advantage recursion restarts (bootstrapping from
//! V(s') unless the state was terminal).
//!
//! delta_t = r_t + gamma (1 - done_t) V(s'_t) - V(s_t)
//! A_t     = delta_t + gamma lambda c_t A_{t+1},  c_t = 1 if t continues into t + 1
//! R_t     = A_t + V(s_t)

/// Returns (advantages, returns) in the batch's own order.
#[allow(clippy::too_many_arguments)]
pub fn gae(stream: &[u64], seq: &[u64], reward: &[f32], done: &[f32], truncated: &[f32], v: &[f64], v_next: &[f64], gamma: f64, lambda: f64) -> (Vec<f64>, Vec<f64>) {
    let n = reward.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (stream.get(i).copied().unwrap_or(0), seq.get(i).copied().unwrap_or(i as u64)));
    let mut adv = vec![0.0; n];
    let mut next_adv = 0.0;
    for k in (0..n).rev() {
        let i = order[k];
        let terminal = done[i] > 0.5;
        let cut = terminal || truncated.get(i).is_some_and(|t| *t > 0.5);
        let continues = !cut
            && k + 1 < n
            && stream.get(order[k + 1]) == stream.get(i)
            && seq.get(order[k + 1]).copied() == seq.get(i).map(|s| s + 1);
        let boot = if terminal { 0.0 } else { v_next[i] };
        let delta = reward[i] as f64 + gamma * boot - v[i];
        let a = delta + if continues { gamma * lambda * next_adv } else { 0.0 };
        adv[i] = a;
        next_adv = a;
    }
    let ret = adv.iter().zip(v).map(|(a, v)| a + v).collect();
    (adv, ret)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_hand_computed_trajectory() {
        // Two streams, shuffled; stream 1 ends terminally at seq 2.
        let stream = [1, 2, 1, 1, 2];
        let seq = [1, 7, 0, 2, 8];
        let reward = [1.0, 0.5, 0.0, 2.0, 0.5];
        let done = [0.0, 0.0, 0.0, 1.0, 0.0];
        let trunc = [0.0; 5];
        let v = [0.5, 0.1, 0.2, 0.3, 0.4];
        let vn = [0.3, 0.4, 0.5, 9.0, 0.6];
        let (g, l) = (0.9, 0.8);
        let (adv, ret) = gae(&stream, &seq, &reward, &done, &trunc, &v, &vn, g, l);
        // Stream 1: seq 0 (idx 2), seq 1 (idx 0), seq 2 (idx 3, terminal).
        let d3 = 2.0 - 0.3;
        let d0 = 1.0 + g * 0.3 - 0.5;
        let d2 = 0.0 + g * 0.5 - 0.2;
        let a3 = d3;
        let a0 = d0 + g * l * a3;
        let a2 = d2 + g * l * a0;
        assert!((adv[3] - a3).abs() < 1e-12 && (adv[0] - a0).abs() < 1e-12 && (adv[2] - a2).abs() < 1e-12);
        // Stream 2: seq 7 (idx 1), seq 8 (idx 4), cut by the end of data: bootstrap.
        let a4 = 0.5 + g * 0.6 - 0.4;
        let a1 = 0.5 + g * 0.4 - 0.1 + g * l * a4;
        assert!((adv[4] - a4).abs() < 1e-12 && (adv[1] - a1).abs() < 1e-12);
        assert!((ret[1] - (a1 + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn gaps_and_truncation_cut_the_recursion() {
        let (adv, _) = gae(&[0, 0], &[0, 2], &[1.0, 1.0], &[0.0, 0.0], &[0.0, 0.0], &[0.0, 0.0], &[0.0, 0.0], 0.9, 0.9);
        assert_eq!(adv, vec![1.0, 1.0], "seq gap: no continuation");
        let (adv, _) = gae(&[0, 0], &[0, 1], &[1.0, 1.0], &[0.0, 0.0], &[1.0, 0.0], &[0.0, 0.0], &[0.0, 0.0], 0.9, 0.9);
        assert_eq!(adv, vec![1.0, 1.0], "truncation: no continuation");
    }
}
