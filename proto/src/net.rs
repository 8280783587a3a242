//! The Zenoh session configuration every role shares.
//!
//! Defaults: peer mode, multicast scouting off (it is unreliable in containers and
//! CI), explicit `listen` and `connect` endpoints. A JSON5 file (`zenoh_config`)
//! gives the base, for TLS, user/password or access control; flags and the
//! environment override it:
//! - `NAVRL_ZENOH_MODE` (peer, client, router),
//! - `NAVRL_ZENOH_LISTEN`, `NAVRL_ZENOH_CONNECT` (comma-separated endpoints),
//! - `NAVRL_ZENOH_MULTICAST` (true or false),
//! - `NAVRL_ZENOH_USER`, `NAVRL_ZENOH_PASSWORD`: this process's user/password
//!   credentials (secrets belong in the environment, not in a shared file).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// peer, client or router; the replay server of a lab cluster is the router.
    pub mode: Option<String>,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// A Zenoh JSON5 configuration file used as the base.
    pub zenoh_config: Option<PathBuf>,
    /// The learner's weights signing key (made on first use; `<file>.pub` holds its
    /// public half). `navrl train` and `navrl learner` default to `<run dir>/weights.key`.
    pub weights_key: Option<PathBuf>,
    /// The key weights must be signed with: 64 hex characters, or a file holding them
    /// (e.g. the learner's `weights.key.pub`).
    pub weights_public_key: Option<String>,
    /// Accept unsigned weights, and weights signed by anyone.
    pub insecure: bool,
    /// User/password credentials, from the environment only.
    #[serde(skip)]
    pub credentials: Option<(String, String)>,
}

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("zenoh config file {path}: {reason}")]
    File { path: String, reason: String },
    #[error("zenoh config key `{key}`: {reason}")]
    Key { key: String, reason: String },
    #[error("environment variable {var}: {reason}")]
    Env { var: &'static str, reason: String },
}

impl NetConfig {
    /// What weights this process accepts.
    pub fn trust(&self) -> Result<crate::auth::Trust, NetError> {
        match (&self.weights_public_key, self.insecure) {
            (_, true) => Ok(crate::auth::Trust::Anyone),
            (Some(k), false) => crate::auth::Trust::from_public(k).map_err(|e| NetError::Key { key: "net.weights_public_key".into(), reason: e.to_string() }),
            (None, false) => Err(NetError::Key { key: "net.weights_public_key".into(), reason: "not set: give the learner's public key (it prints it, and writes it beside its key as weights.key.pub) with --weights-public-key, or accept unsigned weights with --insecure".into() }),
        }
    }

    /// Applies `NAVRL_ZENOH_*` environment overrides.
    pub fn with_env(mut self) -> Result<NetConfig, NetError> {
        let list = |s: String| s.split(',').map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect::<Vec<_>>();
        if let Ok(m) = std::env::var("NAVRL_ZENOH_MODE") {
            self.mode = Some(m);
        }
        if let Ok(l) = std::env::var("NAVRL_ZENOH_LISTEN") {
            self.listen = list(l);
        }
        if let Ok(c) = std::env::var("NAVRL_ZENOH_CONNECT") {
            self.connect = list(c);
        }
        match (std::env::var("NAVRL_ZENOH_USER"), std::env::var("NAVRL_ZENOH_PASSWORD")) {
            (Ok(u), Ok(p)) => self.credentials = Some((u, p)),
            (Ok(_), Err(_)) => return Err(NetError::Env { var: "NAVRL_ZENOH_PASSWORD", reason: "NAVRL_ZENOH_USER is set without it".into() }),
            _ => {}
        }
        if let Ok(v) = std::env::var("NAVRL_ZENOH_MULTICAST") {
            self.multicast_scouting = match v.as_str() {
                "1" | "true" | "yes" => true,
                "0" | "false" | "no" => false,
                other => return Err(NetError::Env { var: "NAVRL_ZENOH_MULTICAST", reason: format!("expected true or false, got `{other}`") }),
            };
        }
        Ok(self)
    }

    /// Checks an endpoint: `tcp/host:port` or `tls/host:port` (the links navrl builds in),
    /// optionally followed by `#` metadata.
    pub fn check_endpoint(e: &str) -> Result<(), NetError> {
        let bad = |reason: String| NetError::Key { key: format!("endpoint `{e}`"), reason };
        let body = e.split('#').next().unwrap_or(e);
        let (proto, addr) = body.split_once('/').ok_or_else(|| bad("expected <protocol>/<host>:<port>".into()))?;
        if !matches!(proto, "tcp" | "tls") {
            return Err(bad(format!("protocol `{proto}` is not built into navrl (tcp, tls)")));
        }
        let (host, port) = addr.rsplit_once(':').ok_or_else(|| bad("missing :<port>".into()))?;
        if host.is_empty() {
            return Err(bad("missing host".into()));
        }
        port.parse::<u16>().map_err(|_| bad(format!("port `{port}` is not a number in 0..=65535")))?;
        Ok(())
    }

    /// Builds the Zenoh configuration.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, NetError> {
        for e in self.listen.iter().chain(&self.connect) {
            Self::check_endpoint(e)?;
        }
        let mut c = match &self.zenoh_config {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| NetError::File { path: p.display().to_string(), reason: e.to_string() })?,
            None => zenoh::Config::default(),
        };
        let mut set = |key: &str, value: String| c.insert_json5(key, &value).map_err(|e| NetError::Key { key: key.into(), reason: e.to_string() });
        if let Some(m) = &self.mode {
            if !matches!(m.as_str(), "peer" | "client" | "router") {
                return Err(NetError::Key { key: "mode".into(), reason: format!("`{m}` is not peer, client or router") });
            }
            set("mode", format!("{m:?}"))?;
        }
        set("scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        if !self.listen.is_empty() {
            set("listen/endpoints", serde_json::to_string(&self.listen).expect("strings serialise"))?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", serde_json::to_string(&self.connect).expect("strings serialise"))?;
        }
        if let Some((u, p)) = &self.credentials {
            set("transport/auth/usrpwd/user", serde_json::to_string(u).expect("strings serialise"))?;
            set("transport/auth/usrpwd/password", serde_json::to_string(p).expect("strings serialise"))?;
        }
        // A dead peer should be noticed in seconds, not the default 10 s.
        set("transport/link/tx/lease", "3000".into())?;
        // No message larger than navrl's largest kind (weights), instead of Zenoh's 1 GiB.
        set("transport/link/rx/max_message_size", (crate::codec::MAX_PAYLOAD + 4096).to_string())?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_and_rejects() {
        let n = NetConfig { mode: Some("router".into()), listen: vec!["tcp/127.0.0.1:0".into()], ..Default::default() };
        let z = n.to_zenoh().unwrap();
        assert!(z.get_json("mode").unwrap().contains("router"));
        assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(z.get_json("transport/link/rx/max_message_size").unwrap(), ((128 << 20) + 4096).to_string());
        let bad = NetConfig { mode: Some("hub".into()), ..Default::default() };
        assert!(bad.to_zenoh().unwrap_err().to_string().contains("hub"));
        let bad = NetConfig { listen: vec!["carrier-pigeon/x".into()], ..Default::default() };
        assert!(bad.to_zenoh().is_err(), "bad endpoint");
        // The configurations shipped for lab machines load.
        for f in ["router", "tls", "usrpwd", "acl", "client"] {
            let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../deploy/zenoh/{f}.json5"));
            let n = NetConfig { zenoh_config: Some(p.clone()), ..Default::default() };
            n.to_zenoh().unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
        let missing = NetConfig { zenoh_config: Some("/nonexistent/z.json5".into()), ..Default::default() };
        assert!(missing.to_zenoh().unwrap_err().to_string().contains("/nonexistent/z.json5"));
    }
}
