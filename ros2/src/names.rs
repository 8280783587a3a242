//! Names on rmw_zenoh's wire: topic resolution (rcl's rules), data key expressions,
//! liveliness tokens of the ROS graph and their QoS strings (rmw_zenoh's
//! `docs/design.md` and `liveliness_utils.cpp`).
//!
//! - data: `<domain>/<topic without its leading slash>/<pkg>::msg::dds_::<Msg>_/RIHS01_<hash>`;
//! - node: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>`;
//! - publisher and subscriber: `@ros2_lv/<domain>/<zid>/<nid>/<eid>/MP|MS/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>`,
//!
//! where enclave, namespace and topic have every `/` replaced by `%`.

use std::fmt;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    #[error("{what} `{name}`: {reason}")]
    Invalid { what: &'static str, name: String, reason: String },
    #[error("liveliness token `{token}`: {reason}")]
    Token { token: String, reason: String },
}

fn invalid(what: &'static str, name: &str, reason: &str) -> NameError {
    NameError::Invalid { what, name: name.to_string(), reason: reason.to_string() }
}

/// rcl's characters: letters, digits, `_` and the separators.
fn check_chars(what: &'static str, name: &str, extra: &[char]) -> Result<(), NameError> {
    if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '/' || extra.contains(c))) {
        return Err(invalid(what, name, &format!("character {c:?} is not allowed (letters, digits, _ and /)")));
    }
    if name.contains("//") {
        return Err(invalid(what, name, "contains `//`"));
    }
    if name.split('/').any(|t| t.starts_with(|c: char| c.is_ascii_digit())) {
        return Err(invalid(what, name, "a token starts with a digit"));
    }
    Ok(())
}

/// A namespace: `/` or `/a/b`.
pub fn check_namespace(ns: &str) -> Result<(), NameError> {
    if !ns.starts_with('/') {
        return Err(invalid("namespace", ns, "must start with `/`"));
    }
    if ns.len() > 1 && ns.ends_with('/') {
        return Err(invalid("namespace", ns, "must not end with `/`"));
    }
    check_chars("namespace", ns, &[])
}

/// A node name: one token.
pub fn check_node_name(name: &str) -> Result<(), NameError> {
    if name.is_empty() || name.contains('/') {
        return Err(invalid("node name", name, "must be one non-empty token without `/`"));
    }
    check_chars("node name", name, &[])
}

/// The fully qualified name of `topic` for a node in `ns` called `node`: absolute
/// names stay, relative ones go under the namespace, `~/x` under the node.
pub fn resolve_topic(ns: &str, node: &str, topic: &str) -> Result<String, NameError> {
    if topic.is_empty() {
        return Err(invalid("topic", topic, "is empty"));
    }
    if topic.len() > 1 && topic.ends_with('/') {
        return Err(invalid("topic", topic, "must not end with `/`"));
    }
    let base = if ns == "/" { String::new() } else { ns.to_string() };
    let full = if topic.starts_with('/') {
        topic.to_string()
    } else if let Some(rest) = topic.strip_prefix("~/") {
        format!("{base}/{node}/{rest}")
    } else if topic == "~" {
        format!("{base}/{node}")
    } else {
        format!("{base}/{topic}")
    };
    check_chars("topic", &full, &[])?;
    if full == "/" {
        return Err(invalid("topic", topic, "resolves to `/`"));
    }
    Ok(full)
}

/// `/` -> `%`, as rmw_zenoh mangles names in tokens.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The data key expression of a fully qualified topic.
pub fn topic_key(domain: u32, topic: &str, dds_type: &str, hash: &str) -> String {
    format!("{domain}/{}/{dds_type}/{hash}", topic.trim_start_matches('/').trim_end_matches('/'))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reliability {
    Reliable,
    BestEffort,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    Volatile,
    TransientLocal,
}

/// The QoS a token announces (history is always keep-last here).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub reliability: Reliability,
    pub durability: Durability,
    pub depth: u32,
}

impl Qos {
    /// rclcpp's `QoS(10)`: reliable, volatile, keep last 10.
    pub const DEFAULT: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 10 };
    /// rclcpp's `SensorDataQoS`: best effort, keep last 5.
    pub const SENSOR_DATA: Qos = Qos { reliability: Reliability::BestEffort, durability: Durability::Volatile, depth: 5 };

    /// `<rel>:<dur>:<hist>,<depth>:<deadline>:<lifespan>:<liveliness>,<lease>`, each
    /// field empty where it is rmw_zenoh's default (reliable, volatile, keep last 42,
    /// infinite durations, automatic liveliness).
    pub fn to_keyexpr(&self) -> String {
        let rel = match self.reliability {
            Reliability::Reliable => "",
            Reliability::BestEffort => "2",
        };
        let dur = match self.durability {
            Durability::Volatile => "",
            Durability::TransientLocal => "1",
        };
        let depth = if self.depth == 42 { String::new() } else { self.depth.to_string() };
        format!("{rel}:{dur}:,{depth}:,:,:,,")
    }

    pub fn parse(s: &str) -> Option<Qos> {
        let parts: Vec<&str> = s.split(':').collect();
        if parts.len() < 6 {
            return None;
        }
        let reliability = match parts[0] {
            "" | "1" => Reliability::Reliable,
            "2" => Reliability::BestEffort,
            _ => return None,
        };
        let durability = match parts[1] {
            "" | "2" => Durability::Volatile,
            "1" => Durability::TransientLocal,
            _ => return None,
        };
        let (_, depth) = parts[2].split_once(',')?;
        let depth = if depth.is_empty() { 42 } else { depth.parse().ok()? };
        if parts[3].split(',').count() < 2 || parts[4].split(',').count() < 2 || parts[5].split(',').count() < 3 {
            return None;
        }
        Some(Qos { reliability, durability, depth })
    }
}

/// What a liveliness token announces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
}

impl EntityKind {
    fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// One entity of the ROS graph, as its liveliness token names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Token {
    pub domain: u32,
    pub zid: String,
    pub nid: u64,
    pub eid: u64,
    pub kind: EntityKind,
    pub enclave: String,
    pub namespace: String,
    pub node: String,
    /// Fully qualified topic, DDS type name, RIHS01 hash and QoS (endpoints only).
    pub topic: Option<(String, String, String, Qos)>,
}

impl fmt::Display for Token {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "@ros2_lv/{}/{}/{}/{}/{}/{}/{}/{}", self.domain, self.zid, self.nid, self.eid, self.kind.code(), mangle(&self.enclave), mangle(&self.namespace), mangle(&self.node))?;
        if let Some((topic, ty, hash, qos)) = &self.topic {
            write!(f, "/{}/{ty}/{hash}/{}", mangle(topic), qos.to_keyexpr())?;
        }
        Ok(())
    }
}

impl Token {
    /// Parses a token (extra trailing parts, which newer rmw_zenoh releases add, are ignored).
    pub fn parse(s: &str) -> Result<Token, NameError> {
        let bad = |reason: &str| NameError::Token { token: s.to_string(), reason: reason.to_string() };
        let p: Vec<&str> = s.split('/').collect();
        if p.len() < 9 || p[0] != "@ros2_lv" {
            return Err(bad("expected `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<namespace>/<node>[/...]`"));
        }
        if p.iter().take(9).any(|x| x.is_empty()) {
            return Err(bad("empty part"));
        }
        let num = |x: &str, what: &str| x.parse::<u64>().map_err(|_| bad(&format!("{what} `{x}` is not a number")));
        let kind = match p[5] {
            "NN" => EntityKind::Node,
            "MP" => EntityKind::Publisher,
            "MS" => EntityKind::Subscription,
            other => return Err(bad(&format!("entity kind `{other}` is not NN, MP or MS"))),
        };
        let unmangle = |x: &str| x.replace('%', "/");
        let topic = match kind {
            EntityKind::Node => None,
            _ => {
                if p.len() < 13 || p[9..13].iter().any(|x| x.is_empty()) {
                    return Err(bad("an endpoint token needs topic, type, hash and QoS"));
                }
                let qos = Qos::parse(p[12]).ok_or_else(|| bad(&format!("QoS `{}` does not parse", p[12])))?;
                Some((unmangle(p[9]), p[10].to_string(), p[11].to_string(), qos))
            }
        };
        Ok(Token {
            domain: num(p[1], "domain")? as u32,
            zid: p[2].to_string(),
            nid: num(p[3], "node id")?,
            eid: num(p[4], "entity id")?,
            kind,
            enclave: unmangle(p[6]),
            namespace: unmangle(p[7]),
            node: unmangle(p[8]),
            topic,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolves_like_rcl() {
        assert_eq!(resolve_topic("/", "n", "scan").unwrap(), "/scan");
        assert_eq!(resolve_topic("/robot1", "n", "scan").unwrap(), "/robot1/scan");
        assert_eq!(resolve_topic("/robot1", "n", "/tf").unwrap(), "/tf");
        assert_eq!(resolve_topic("/a", "n", "~/state").unwrap(), "/a/n/state");
        assert!(resolve_topic("/", "n", "bad topic").is_err());
        assert!(resolve_topic("/", "n", "a//b").is_err());
        assert!(resolve_topic("/", "n", "").is_err());
        assert!(check_namespace("robot").is_err() && check_namespace("/r1").is_ok());
    }

    #[test]
    fn keys_and_tokens_as_rmw_zenoh_writes_them() {
        let h = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a";
        let ty = "geometry_msgs::msg::dds_::Twist_";
        assert_eq!(topic_key(0, "/robot1/cmd_vel", ty, h), format!("0/robot1/cmd_vel/{ty}/{h}"));
        let node = Token { domain: 0, zid: "aac3178e146ba6f1fc6e6a4085e77f21".into(), nid: 0, eid: 0, kind: EntityKind::Node, enclave: "/".into(), namespace: "/".into(), node: "my_node".into(), topic: None };
        assert_eq!(node.to_string(), "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/my_node");
        let publ = Token { eid: 1, kind: EntityKind::Publisher, topic: Some(("/cmd_vel".into(), ty.into(), h.into(), Qos::DEFAULT)), ..node.clone() };
        let s = publ.to_string();
        assert_eq!(s, format!("@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/1/MP/%/%/my_node/%cmd_vel/{ty}/{h}/::,10:,:,:,,"));
        assert_eq!(Token::parse(&s).unwrap(), publ);
        assert_eq!(Token::parse(&node.to_string()).unwrap(), node);
        // Captured from Jazzy 0.2.13's static_transform_publisher.
        let cap = "@ros2_lv/87/35014fbe89d585c32f08f47d73e62323/0/11/MP/%/%/stp/%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087/:1:,1:,:,:,,";
        let t = Token::parse(cap).unwrap();
        assert_eq!(t.topic.as_ref().unwrap().3, Qos { reliability: Reliability::Reliable, durability: Durability::TransientLocal, depth: 1 });
        assert_eq!(t.to_string(), cap);
        assert_eq!(Qos::SENSOR_DATA.to_keyexpr(), "2::,5:,:,:,,");
        assert!(Token::parse("@ros2_lv/0/z/0/0/XX/%/%/n").is_err());
        assert!(Token::parse("@ros2_lv/0/z/0/0/MP/%/%/n").is_err(), "endpoint without topic");
        assert!(Qos::parse("::,10:,:,:,").is_none(), "rmw_zenoh's parser needs three liveliness parts");
    }
}
