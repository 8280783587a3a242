//! Stacking, z = [s_t, s_{t-1}, ..., s_{t-k+1}] (eq. 3 has k = 2). At the start of an
//! episode there is no history: the missing states are taken equal to the first s_t.

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameStack {
    /// The last k - 1 states, newest first, laid end to end. The same two fields as
    /// before k was a key, so lockstep cuts written then still read.
    prev: Vec<f32>,
    fresh: bool,
}

impl FrameStack {
    /// A stack of `frames` states of `state_dim` values (`frames` >= 1).
    pub fn new(state_dim: usize, frames: usize) -> Self {
        FrameStack { prev: vec![0.0; state_dim * frames.saturating_sub(1)], fresh: true }
    }

    /// Values of history held: (frames - 1) x state_dim.
    pub fn history_len(&self) -> usize {
        self.prev.len()
    }

    /// Forgets the history (call at every episode start).
    pub fn reset(&mut self) {
        self.fresh = true;
    }

    /// Writes [s, history] into `out` (frames x state_dim) and remembers s. No allocation.
    pub fn push(&mut self, s: &[f32], out: &mut [f32]) {
        let (d, h) = (s.len(), self.prev.len());
        assert!(d > 0 && h % d == 0 && out.len() == d + h, "stack sizes");
        if self.fresh {
            self.prev.chunks_exact_mut(d).for_each(|c| c.copy_from_slice(s));
            self.fresh = false;
        }
        out[..d].copy_from_slice(s);
        out[d..].copy_from_slice(&self.prev);
        // Shift the history one state older and put s in front.
        if h > 0 {
            self.prev.copy_within(..h - d, d);
            self.prev[..d].copy_from_slice(s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_duplicates_then_shifts() {
        let mut st = FrameStack::new(2, 2);
        let mut z = [0.0; 4];
        st.push(&[1.0, 2.0], &mut z);
        assert_eq!(z, [1.0, 2.0, 1.0, 2.0]);
        st.push(&[3.0, 4.0], &mut z);
        assert_eq!(z, [3.0, 4.0, 1.0, 2.0]);
        st.reset();
        st.push(&[5.0, 6.0], &mut z);
        assert_eq!(z, [5.0, 6.0, 5.0, 6.0]);
    }

    #[test]
    fn deeper_stacks_keep_newest_first() {
        let mut st = FrameStack::new(1, 3);
        let mut z = [0.0; 3];
        st.push(&[1.0], &mut z);
        assert_eq!(z, [1.0, 1.0, 1.0]);
        st.push(&[2.0], &mut z);
        assert_eq!(z, [2.0, 1.0, 1.0]);
        st.push(&[3.0], &mut z);
        assert_eq!(z, [3.0, 2.0, 1.0]);
        st.push(&[4.0], &mut z);
        assert_eq!(z, [4.0, 3.0, 2.0]);
        st.reset();
        st.push(&[9.0], &mut z);
        assert_eq!(z, [9.0, 9.0, 9.0]);
        let mut one = FrameStack::new(2, 1);
        let mut z1 = [0.0; 2];
        one.push(&[7.0, 8.0], &mut z1);
        one.push(&[5.0, 6.0], &mut z1);
        assert_eq!(z1, [5.0, 6.0]);
    }
}
