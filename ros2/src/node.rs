//! A ROS 2 node on a Zenoh session, as rmw_zenoh makes one: a liveliness token for
//! the node, one per publisher and subscription, data on the exact typed key, and
//! the 33-byte attachment on every sample. No ROS install is involved.
//!
//! Entity ids count from 0 per node (the node takes 0); a publisher's GID is the
//! XXH3-128 of its token, low half first, as rmw_zenoh derives it.

use crate::attachment::Attachment;
use crate::msg::RosMessage;
use crate::names::{check_namespace, check_node_name, resolve_topic, topic_key, EntityKind, NameError, Qos, Token};
use crate::typehash::{dds_type_name, rihs01};
use std::marker::PhantomData;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Where the node lives in the ROS graph.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeConfig {
    /// `ROS_DOMAIN_ID`.
    pub domain: u32,
    pub namespace: String,
    pub name: String,
    pub enclave: String,
}

impl NodeConfig {
    /// A node called `name` in `namespace`, on the domain `ROS_DOMAIN_ID` names (0 when unset).
    pub fn from_env(name: &str, namespace: &str) -> Result<NodeConfig, RosError> {
        let domain = match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v.trim().parse::<u32>().map_err(|_| RosError::Config(format!("ROS_DOMAIN_ID `{v}` is not a number")))?,
            _ => 0,
        };
        Ok(NodeConfig { domain, namespace: namespace.to_string(), name: name.to_string(), enclave: "/".into() })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RosError {
    #[error(transparent)]
    Name(#[from] NameError),
    #[error("{0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn z(e: zenoh::Error) -> RosError {
    RosError::Zenoh(e.to_string())
}

pub struct Node {
    session: zenoh::Session,
    cfg: NodeConfig,
    zid: String,
    next_id: AtomicU64,
    _token: LivelinessToken,
}

/// A typed topic: its fully qualified name and data key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topic {
    pub name: String,
    pub key: String,
    pub dds_type: String,
    pub hash: String,
}

impl Node {
    pub async fn new(session: zenoh::Session, cfg: NodeConfig) -> Result<Node, RosError> {
        check_namespace(&cfg.namespace)?;
        check_node_name(&cfg.name)?;
        let zid = session.zid().to_string();
        let token = Token { domain: cfg.domain, zid: zid.clone(), nid: 0, eid: 0, kind: EntityKind::Node, enclave: cfg.enclave.clone(), namespace: cfg.namespace.clone(), node: cfg.name.clone(), topic: None };
        let t = session.liveliness().declare_token(token.to_string()).await.map_err(z)?;
        Ok(Node { session, cfg, zid, next_id: AtomicU64::new(1), _token: t })
    }

    pub fn config(&self) -> &NodeConfig {
        &self.cfg
    }

    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The topic `name` resolves to, typed `M`.
    pub fn topic<M: RosMessage>(&self, name: &str) -> Result<Topic, RosError> {
        let full = resolve_topic(&self.cfg.namespace, &self.cfg.name, name)?;
        let dds_type = dds_type_name(M::TYPE);
        let hash = rihs01(M::TYPE).map_err(|e| RosError::Config(e.to_string()))?;
        Ok(Topic { key: topic_key(self.cfg.domain, &full, &dds_type, &hash), name: full, dds_type, hash })
    }

    fn endpoint_token(&self, kind: EntityKind, t: &Topic, qos: Qos) -> Token {
        let eid = self.next_id.fetch_add(1, Ordering::Relaxed);
        Token {
            domain: self.cfg.domain,
            zid: self.zid.clone(),
            nid: 0,
            eid,
            kind,
            enclave: self.cfg.enclave.clone(),
            namespace: self.cfg.namespace.clone(),
            node: self.cfg.name.clone(),
            topic: Some((t.name.clone(), t.dds_type.clone(), t.hash.clone(), qos)),
        }
    }

    /// A publisher of `M` on `name`, announced with its `MP` token.
    pub async fn publisher<M: RosMessage>(&self, name: &str, qos: Qos) -> Result<RosPublisher<M>, RosError> {
        let t = self.topic::<M>(name)?;
        let token = self.endpoint_token(EntityKind::Publisher, &t, qos).to_string();
        let gid = xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes();
        // rmw_zenoh publishes reliable keep-last topics with Drop: a stale command is
        // worth less than the next one.
        let publisher = self.session.declare_publisher(t.key.clone()).congestion_control(CongestionControl::Drop).await.map_err(z)?;
        let token = self.session.liveliness().declare_token(token).await.map_err(z)?;
        Ok(RosPublisher { publisher, gid, seq: AtomicI64::new(0), topic: t, _token: token, _m: PhantomData })
    }

    /// Announces a subscription of `M` on `name` (its `MS` token) and returns the
    /// topic, whose `key` the caller subscribes to with the handler it needs.
    pub async fn subscription<M: RosMessage>(&self, name: &str, qos: Qos) -> Result<(Topic, LivelinessToken), RosError> {
        let t = self.topic::<M>(name)?;
        let token = self.endpoint_token(EntityKind::Subscription, &t, qos).to_string();
        let token = self.session.liveliness().declare_token(token).await.map_err(z)?;
        Ok((t, token))
    }
}

/// A typed publisher that attaches rmw_zenoh's attachment to every sample.
pub struct RosPublisher<M> {
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    seq: AtomicI64,
    pub topic: Topic,
    _token: LivelinessToken,
    _m: PhantomData<fn(&M)>,
}

impl<M: RosMessage> RosPublisher<M> {
    fn next_attachment(&self) -> [u8; crate::attachment::LEN] {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0);
        Attachment { sequence_number: seq, source_timestamp_ns: now, gid: self.gid }.encode()
    }

    /// Publishes from any thread without an async runtime (Drop congestion control:
    /// it never blocks on a slow link).
    pub fn put(&self, m: &M) -> Result<(), RosError> {
        self.publisher.put(crate::cdr::encode(m)).attachment(self.next_attachment().to_vec()).wait().map_err(z)
    }

    pub async fn put_async(&self, m: &M) -> Result<(), RosError> {
        self.publisher.put(crate::cdr::encode(m)).attachment(self.next_attachment().to_vec()).await.map_err(z)
    }

    pub fn gid(&self) -> [u8; 16] {
        self.gid
    }

    /// Samples published so far.
    pub fn published(&self) -> u64 {
        self.seq.load(Ordering::Relaxed).max(0) as u64
    }
}
