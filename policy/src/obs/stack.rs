//! Two-step stacking, z = [s_t, s_{t-1}] (eq. 3). At the first step of an episode
//! there is no s_{t-1}: it is taken equal to s_t.

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameStack {
    prev: Vec<f32>,
    fresh: bool,
}

impl FrameStack {
    pub fn new(state_dim: usize) -> Self {
        FrameStack { prev: vec![0.0; state_dim], fresh: true }
    }

    /// Forgets the previous state (call at every episode start).
    pub fn reset(&mut self) {
        self.fresh = true;
    }

    /// Writes [s, s_prev] into `out` (2 x state_dim) and remembers s. No allocation.
    pub fn push(&mut self, s: &[f32], out: &mut [f32]) {
        let d = self.prev.len();
        assert!(s.len() == d && out.len() == 2 * d, "stack sizes");
        out[..d].copy_from_slice(s);
        if self.fresh {
            out[d..].copy_from_slice(s);
            self.fresh = false;
        } else {
            out[d..].copy_from_slice(&self.prev);
        }
        self.prev.copy_from_slice(s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_duplicates_then_shifts() {
        let mut st = FrameStack::new(2);
        let mut z = [0.0; 4];
        st.push(&[1.0, 2.0], &mut z);
        assert_eq!(z, [1.0, 2.0, 1.0, 2.0]);
        st.push(&[3.0, 4.0], &mut z);
        assert_eq!(z, [3.0, 4.0, 1.0, 2.0]);
        st.reset();
        st.push(&[5.0, 6.0], &mut z);
        assert_eq!(z, [5.0, 6.0, 5.0, 6.0]);
    }
}
