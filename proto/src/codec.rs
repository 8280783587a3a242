//! The one codec. A payload is an 8-byte header, then a bincode 2 body:
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `NVRL` |
//! | 4..6 | schema version, little-endian u16 |
//! | 6 | message kind |
//! | 7 | reserved (0) |
//!
//! Decoding checks, in order: size limit of the kind, header, kind, the bincode body
//! (with the kind's byte limit, so a hostile length prefix cannot allocate more than
//! that kind may ever hold), no trailing bytes, then the message's own validation
//! (finite floats, the run's dimensions, consistent lengths). bincode is pinned to
//! 2.0.x and used only here.

use crate::error::ProtoError;
use bincode::{Decode, Encode};

pub const MAGIC: [u8; 4] = *b"NVRL";
/// 2: transition batches carry the worker's `floor`; replay stats carry refusals.
/// 3: transition and sample batches carry each transition's `horizon` and `last_action` (n-step returns).
/// 4: sample batches carry each item's `key` and `probability` (prioritised replay),
///    and priority updates are a kind.
/// 5: robot stats carry the shield's replaced actions.
///
/// A kind is read from the schema that last changed its body (`Kind::oldest_schema`),
/// so replay logs and snapshots of 3 still load.
pub const SCHEMA_VERSION: u16 = 5;
pub const HEADER: usize = 8;


#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Kind {
    Transitions = 1,
    SampleRequest = 2,
    SampleBatch = 3,
    Weights = 4,
    Stats = 5,
    SensorFrame = 6,
    Command = 7,
    Priorities = 8,
}

impl Kind {
    pub fn from_u8(b: u8) -> Option<Kind> {
        Some(match b {
            1 => Kind::Transitions,
            2 => Kind::SampleRequest,
            3 => Kind::SampleBatch,
            4 => Kind::Weights,
            5 => Kind::Stats,
            6 => Kind::SensorFrame,
            7 => Kind::Command,
            8 => Kind::Priorities,
            _ => return None,
        })
    }

    /// The oldest schema whose body of this kind is still read: the one that last
    /// changed it.
    pub fn oldest_schema(self) -> u16 {
        match self {
            Kind::SampleBatch | Kind::Priorities => 4,
            Kind::Stats => 5,
            Kind::Transitions | Kind::SampleRequest | Kind::Weights | Kind::SensorFrame | Kind::Command => 3,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Kind::Transitions => "transitions",
            Kind::SampleRequest => "sample request",
            Kind::SampleBatch => "sample batch",
            Kind::Weights => "weights",
            Kind::Stats => "stats",
            Kind::SensorFrame => "sensor frame",
            Kind::Command => "command",
            Kind::Priorities => "priority update",
        }
    }

    /// Largest payload accepted for the kind.
    pub fn limit(self) -> usize {
        match self {
            Kind::Transitions => 32 << 20,
            Kind::SampleRequest => 4 << 10,
            Kind::SampleBatch => 64 << 20,
            Kind::Weights => 128 << 20,
            Kind::Stats => 1 << 20,
            Kind::SensorFrame => 1 << 20,
            Kind::Command => 4 << 10,
            Kind::Priorities => 1 << 20,
        }
    }
}

/// The run's dimensions, which every message must match.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    pub obs_dim: usize,
    pub act_dim: usize,
}

/// A message type with its kind and validation.
pub trait Message: Encode + Decode<()> {
    const KIND: Kind;
    fn validate(&self, dims: &Dims) -> Result<(), ProtoError>;
}

/// The wire configuration, with `N` as the most bytes a body may make bincode reserve.
fn config<const N: usize>() -> impl bincode::config::Config {
    bincode::config::standard().with_little_endian().with_fixed_int_encoding().with_limit::<N>()
}

/// Decodes a body under the limit of its kind, so that a length prefix in a small
/// payload cannot reserve more than that kind may ever need.
fn decode_body<M: Message>(body: &[u8]) -> Result<(M, usize), bincode::error::DecodeError> {
    macro_rules! under {
        ($n:expr) => {
            bincode::decode_from_slice(body, config::<{ $n }>())
        };
    }
    match M::KIND {
        Kind::Transitions => under!(32 << 20),
        Kind::SampleRequest => under!(4 << 10),
        Kind::SampleBatch => under!(64 << 20),
        Kind::Weights => under!(128 << 20),
        Kind::Stats => under!(1 << 20),
        Kind::SensorFrame => under!(1 << 20),
        Kind::Command => under!(4 << 10),
        Kind::Priorities => under!(1 << 20),
    }
}

/// The largest payload of any kind: the transport's message size limit.
pub const MAX_PAYLOAD: usize = 128 << 20;

/// Header + body.
pub fn encode<M: Message>(m: &M) -> Vec<u8> {
    // A sizing pass first (float arrays cost one add each): growing a Vec to a 158 KB
    // sample batch would copy it about ten times over.
    let mut size = bincode::enc::write::SizeWriter::default();
    bincode::encode_into_writer(m, &mut size, config::<MAX_PAYLOAD>()).expect("sizing cannot fail");
    let mut out = Vec::with_capacity(HEADER + size.bytes_written);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.push(M::KIND as u8);
    out.push(0);
    bincode::encode_into_std_write(m, &mut out, config::<MAX_PAYLOAD>()).expect("encoding into a Vec cannot fail");
    out
}

/// The kind in a payload's header (after checking magic and version).
pub fn peek_kind(bytes: &[u8]) -> Result<Kind, ProtoError> {
    if bytes.len() < HEADER {
        return Err(ProtoError::TooShort(bytes.len()));
    }
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(ProtoError::BadMagic(magic));
    }
    let v = u16::from_le_bytes([bytes[4], bytes[5]]);
    let kind = Kind::from_u8(bytes[6]);
    let readable = v == SCHEMA_VERSION || (v < SCHEMA_VERSION && kind.is_some_and(|k| v >= k.oldest_schema()));
    if !readable {
        return Err(ProtoError::Version { got: v, want: SCHEMA_VERSION });
    }
    kind.ok_or(ProtoError::UnknownKind(bytes[6]))
}

/// Decodes and validates a message of type `M`.
pub fn decode<M: Message>(bytes: &[u8], dims: &Dims) -> Result<M, ProtoError> {
    let m: M = decode_unvalidated(bytes)?;
    m.validate(dims)?;
    Ok(m)
}

/// Decodes a message of type `M` (limits, header, body, no trailing bytes) without
/// its own validation: for a receiver that must know who sent a message it refuses.
pub fn decode_unvalidated<M: Message>(bytes: &[u8]) -> Result<M, ProtoError> {
    let want = M::KIND;
    if bytes.len() > want.limit() {
        return Err(ProtoError::TooLarge { kind: want.name(), len: bytes.len(), limit: want.limit() });
    }
    let got = peek_kind(bytes)?;
    if got != want {
        return Err(ProtoError::WrongKind { want: want.name(), got: got.name() });
    }
    let (m, used): (M, usize) = decode_body(&bytes[HEADER..]).map_err(|e| ProtoError::Body { kind: want.name(), reason: e.to_string() })?;
    let trailing = bytes.len() - HEADER - used;
    if trailing != 0 {
        return Err(ProtoError::Trailing { kind: want.name(), trailing });
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::*;
    use crate::F32s;
    use proptest::prelude::*;

    const D: Dims = Dims { obs_dim: 4, act_dim: 2 };

    fn batch(n: usize, base: u64) -> TransitionBatch {
        let f = |k: usize, s: f32| F32s((0..k).map(|i| i as f32 * s).collect());
        TransitionBatch {
            worker: "w-1".into(),
            epoch: 3,
            floor: base,
            obs_dim: 4,
            act_dim: 2,
            seq: (base..base + n as u64).collect(),
            policy_version: vec![7; n],
            env_slot: (0..n as u32).collect(),
            step: vec![1; n],
            obs: f(4 * n, 0.5),
            next_obs: f(4 * n, 0.25),
            action: f(2 * n, 0.1),
            prev_action: f(2 * n, -0.1),
            reward: f(n, 1.0),
            done: vec![0; n],
            truncated: vec![0; n],
            logp: F32s::default(),
            ..Default::default()
        }
    }

    #[test]
    fn round_trip_and_checks() {
        let b = batch(5, 10);
        let bytes = encode(&b);
        assert_eq!(&bytes[..4], b"NVRL");
        assert_eq!(decode::<TransitionBatch>(&bytes, &D).unwrap(), b);
        assert!(matches!(decode::<Weights>(&bytes, &D), Err(ProtoError::WrongKind { .. })));
        assert!(matches!(decode::<TransitionBatch>(&bytes, &Dims { obs_dim: 5, act_dim: 2 }), Err(ProtoError::Dims { .. })));
        let mut nan = b.clone();
        nan.reward.0[2] = f32::NAN;
        assert_eq!(decode::<TransitionBatch>(&encode(&nan), &D), Err(ProtoError::NonFinite { field: "reward", index: 2 }));
        let mut short = b.clone();
        short.obs.0.pop();
        assert!(matches!(decode::<TransitionBatch>(&encode(&short), &D), Err(ProtoError::Length { field: "obs", .. })));
        let mut bad = bytes.clone();
        bad[4] = 9;
        assert!(matches!(decode::<TransitionBatch>(&bad, &D), Err(ProtoError::Version { .. })));
        let mut trailing = bytes.clone();
        trailing.push(0);
        assert!(matches!(decode::<TransitionBatch>(&trailing, &D), Err(ProtoError::Trailing { .. })));
        let mut w = b.clone();
        w.worker = "a/b".into();
        assert!(matches!(decode::<TransitionBatch>(&encode(&w), &D), Err(ProtoError::Invalid { field: "worker", .. })));
    }

    /// Each kind is read from the schema that last changed its body: a transition
    /// batch of schema 3 (what an older replay log holds) still loads, a sample batch
    /// of 3 and robot stats of 4 do not.
    #[test]
    fn a_kind_is_read_from_the_schema_that_last_changed_it() {
        let mut old = encode(&batch(3, 0));
        for v in [3, 4] {
            old[4] = v;
            assert_eq!(decode::<TransitionBatch>(&old, &D).unwrap(), batch(3, 0), "schema {v}");
        }
        let mut sample = encode(&SampleBatch { obs_dim: 4, act_dim: 2, ..Default::default() });
        sample[4] = 3;
        assert!(matches!(decode::<SampleBatch>(&sample, &D), Err(ProtoError::Version { got: 3, want: 5 })));
        sample[4] = 4;
        assert!(decode::<SampleBatch>(&sample, &D).is_ok());
        let stats = Stats::Robot(RobotStats { robot: "r1".into(), shield_replaced: 7, ..Default::default() });
        let mut robot = encode(&stats);
        assert_eq!(decode::<Stats>(&robot, &D).unwrap(), stats);
        robot[4] = 4;
        assert!(matches!(decode::<Stats>(&robot, &D), Err(ProtoError::Version { got: 4, want: 5 })));
        old[4] = 2;
        assert!(matches!(decode::<TransitionBatch>(&old, &D), Err(ProtoError::Version { got: 2, .. })));
    }

    #[test]
    fn priority_updates_and_sample_probabilities_are_checked() {
        let ok = PriorityUpdate { key: vec![1, 2], priority: F32s(vec![0.0, 3.5]) };
        assert_eq!(decode::<PriorityUpdate>(&encode(&ok), &D).unwrap(), ok);
        for (bad, field) in [
            (PriorityUpdate { key: vec![1], priority: F32s(vec![]) }, "priority"),
            (PriorityUpdate { key: vec![1], priority: F32s(vec![-1.0]) }, "priority"),
            (PriorityUpdate { key: vec![1], priority: F32s(vec![f32::INFINITY]) }, "priority"),
            (PriorityUpdate { key: vec![0; crate::MAX_PRIORITIES + 1], priority: F32s(vec![1.0; crate::MAX_PRIORITIES + 1]) }, "key"),
        ] {
            let e = decode::<PriorityUpdate>(&encode(&bad), &D).unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
        let mut s = SampleBatch { obs_dim: 4, act_dim: 2, ..Default::default() };
        s.key = vec![7];
        assert!(matches!(decode::<SampleBatch>(&encode(&s), &D), Err(ProtoError::Length { field: "key", .. })));
        s.key.clear();
        s.probability = F32s(vec![0.0]);
        assert!(matches!(decode::<SampleBatch>(&encode(&s), &D), Err(ProtoError::Length { field: "probability", .. })));
    }

    #[test]
    fn n_step_columns_are_checked() {
        let mut b = batch(5, 10);
        b.horizon = vec![1, 3, 16, 2, 1];
        b.last_action = F32s(vec![0.25; 10]);
        assert_eq!(decode::<TransitionBatch>(&encode(&b), &D).unwrap(), b);
        for bad in [0, MAX_HORIZON + 1] {
            let mut h = b.clone();
            h.horizon[3] = bad;
            assert!(matches!(decode::<TransitionBatch>(&encode(&h), &D), Err(ProtoError::Invalid { field: "horizon", .. })), "{bad}");
        }
        let mut short = b.clone();
        short.horizon.pop();
        assert!(matches!(decode::<TransitionBatch>(&encode(&short), &D), Err(ProtoError::Length { field: "horizon", .. })));
        let mut la = b.clone();
        la.last_action.0.pop();
        assert!(matches!(decode::<TransitionBatch>(&encode(&la), &D), Err(ProtoError::Length { field: "last_action", .. })));
        la.last_action = F32s(vec![f32::INFINITY; 10]);
        assert!(matches!(decode::<TransitionBatch>(&encode(&la), &D), Err(ProtoError::NonFinite { field: "last_action", .. })));
    }

    #[test]
    fn hostile_length_prefix_does_not_allocate() {
        // A float array claiming 2^60 elements must fail on the limit, not on OOM.
        let mut bytes = encode(&batch(0, 0));
        let body = HEADER + 8 + 3 + 8 + 8 + 4 + 4; // worker string, epoch, floor, dims
        let at = body + 8 * 4; // skip seq, policy_version, env_slot, step lengths
        bytes.truncate(at);
        bytes.extend_from_slice(&(1u64 << 60).to_le_bytes());
        assert!(matches!(decode::<TransitionBatch>(&bytes, &D), Err(ProtoError::Body { .. })));
    }

    #[test]
    fn each_kind_reserves_at_most_its_own_limit() {
        // A stats message whose `rejected` list claims 100,000 entries (a few MB, well
        // under the largest kind's limit): refused on the stats kind's own 1 MiB.
        let mut s = MAGIC.to_vec();
        s.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
        s.extend_from_slice(&[Kind::Stats as u8, 0]);
        s.extend_from_slice(&0u32.to_le_bytes());
        s.extend_from_slice(&[0; 64]);
        s.extend_from_slice(&100_000u64.to_le_bytes());
        match decode::<Stats>(&s, &D) {
            Err(ProtoError::Body { reason, .. }) => assert!(reason.contains("Limit"), "{reason}"),
            other => panic!("{other:?}"),
        }
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(data in proptest::collection::vec(any::<u8>(), 0..2048)) {
            let _ = decode::<TransitionBatch>(&data, &D);
            let _ = decode::<Weights>(&data, &D);
            let _ = decode::<SampleBatch>(&data, &D);
            let _ = decode::<SampleRequest>(&data, &D);
            let _ = decode::<SensorFrame>(&data, &D);
        }

        #[test]
        fn header_plus_random_body_never_panics(kind in 1u8..9, version in 3u8..6, body in proptest::collection::vec(any::<u8>(), 0..4096)) {
            let mut data = b"NVRL".to_vec();
            data.extend([version, 0]);
            data.push(kind);
            data.push(0);
            data.extend(body);
            let _ = decode::<TransitionBatch>(&data, &D);
            let _ = decode::<Weights>(&data, &D);
            let _ = decode::<SampleBatch>(&data, &D);
            let _ = decode::<Stats>(&data, &D);
            let _ = decode::<PriorityUpdate>(&data, &D);
        }

        #[test]
        fn truncations_are_refused(n in 0usize..20, cut in 0usize..10_000) {
            let bytes = encode(&batch(n, 1));
            let cut = cut % bytes.len();
            prop_assert!(decode::<TransitionBatch>(&bytes[..cut], &D).is_err());
        }

        #[test]
        fn round_trips(n in 0usize..40, base in 0u64..1_000_000, version in any::<u64>()) {
            let mut b = batch(n, base);
            b.policy_version = vec![version; n];
            prop_assert_eq!(decode::<TransitionBatch>(&encode(&b), &D).unwrap(), b);
            let w = Weights { run: "r".into(), version, meta: vec![("k".into(), "v".into())], tensors: vec![NamedTensor { name: "t".into(), shape: vec![2, 3], data: F32s(vec![1.0; 6]) }], signature: vec![3; 64] };
            prop_assert_eq!(decode::<Weights>(&encode(&w), &D).unwrap(), w);
        }
    }
}
