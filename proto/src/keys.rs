//! Key expressions of a run (see docs/architecture.md).
//!
//! | key | put by | taken by |
//! |---|---|---|
//! | `navrl/<run>/transitions/<worker>` | rollout workers | replay server |
//! | `navrl/<run>/replay/sample` (queryable) | replay server replies | learner asks |
//! | `navrl/<run>/replay/priorities` | learner (prioritised tables) | replay server |
//! | `navrl/<run>/weights` (and a queryable for late joiners) | learner | workers, robots, evaluators |
//! | `navrl/<run>/stats/<role>/<id>` | every role | the command line, dashboards |
//! | `navrl/<run>/alive/<role>/<id>` (liveliness) | every role | whoever cares who is up |
//! | `navrl/<run>/robot/<id>/sensors`, `.../cmd` | robot, inference worker | inference worker, robot |

use crate::error::ProtoError;
use crate::messages::check_id;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    run: String,
}

impl Keys {
    pub fn new(run: &str) -> Result<Keys, ProtoError> {
        check_id("run", run)?;
        Ok(Keys { run: run.to_string() })
    }

    pub fn run(&self) -> &str {
        &self.run
    }

    pub fn transitions(&self, worker: &str) -> String {
        format!("navrl/{}/transitions/{worker}", self.run)
    }
    pub fn transitions_all(&self) -> String {
        format!("navrl/{}/transitions/*", self.run)
    }
    pub fn sample(&self) -> String {
        format!("navrl/{}/replay/sample", self.run)
    }
    pub fn priorities(&self) -> String {
        format!("navrl/{}/replay/priorities", self.run)
    }
    pub fn weights(&self) -> String {
        format!("navrl/{}/weights", self.run)
    }
    pub fn stats(&self, role: &str, id: &str) -> String {
        format!("navrl/{}/stats/{role}/{id}", self.run)
    }
    pub fn alive(&self, role: &str, id: &str) -> String {
        format!("navrl/{}/alive/{role}/{id}", self.run)
    }
    pub fn alive_role(&self, role: &str) -> String {
        format!("navrl/{}/alive/{role}/*", self.run)
    }
    pub fn robot_sensors(&self, robot: &str) -> String {
        format!("navrl/{}/robot/{robot}/sensors", self.run)
    }
    pub fn robot_cmd(&self, robot: &str) -> String {
        format!("navrl/{}/robot/{robot}/cmd", self.run)
    }

    /// The id at the end of a key expression (`.../alive/worker/<id>` -> `<id>`).
    pub fn last_chunk(key: &str) -> &str {
        key.rsplit('/').next().unwrap_or(key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_bad_ids() {
        let k = Keys::new("run-1").unwrap();
        assert_eq!(k.transitions("w0"), "navrl/run-1/transitions/w0");
        assert_eq!(Keys::last_chunk(&k.alive("worker", "w3")), "w3");
        assert!(Keys::new("a/b").is_err());
        assert!(Keys::new("**").is_err());
        assert!(Keys::new("").is_err());
    }
}
