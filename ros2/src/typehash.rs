//! RIHS01 type hashes (REP 2011), computed from the message definitions.
//!
//! The hash is SHA-256 over a JSON form of the type description: the type's fields
//! and, sorted by name, every type it refers to, each field as its name and
//! `{type_id, capacity, string_capacity, nested_type_name}` (the ids of
//! `type_description_interfaces/msg/FieldType`; default values are not hashed). The
//! JSON is written with `", "` and `": "` separators, as `rosidl` and rosbags write it.
//!
//! The definitions below are the `.msg` files of Jazzy with comments and defaults
//! removed; rmw_zenoh puts the hash in every key expression and liveliness token.

use sha2::{Digest, Sha256};
use std::collections::BTreeMap;

/// `.msg` definitions of every type navrl speaks, and of the types they nest.
pub const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec"),
    ("std_msgs/msg/Header", "builtin_interfaces/Time stamp\nstring frame_id"),
    ("geometry_msgs/msg/Vector3", "float64 x\nfloat64 y\nfloat64 z"),
    ("geometry_msgs/msg/Point", "float64 x\nfloat64 y\nfloat64 z"),
    ("geometry_msgs/msg/Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w"),
    ("geometry_msgs/msg/Pose", "Point position\nQuaternion orientation"),
    ("geometry_msgs/msg/PoseStamped", "std_msgs/Header header\nPose pose"),
    ("geometry_msgs/msg/PoseWithCovariance", "Pose pose\nfloat64[36] covariance"),
    ("geometry_msgs/msg/Twist", "Vector3 linear\nVector3 angular"),
    ("geometry_msgs/msg/TwistStamped", "std_msgs/Header header\nTwist twist"),
    ("geometry_msgs/msg/TwistWithCovariance", "Twist twist\nfloat64[36] covariance"),
    ("geometry_msgs/msg/Transform", "Vector3 translation\nQuaternion rotation"),
    ("geometry_msgs/msg/TransformStamped", "std_msgs/Header header\nstring child_frame_id\nTransform transform"),
    ("nav_msgs/msg/Odometry", "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"),
    ("nav_msgs/msg/Path", "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses"),
    (
        "sensor_msgs/msg/LaserScan",
        "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities",
    ),
    ("tf2_msgs/msg/TFMessage", "geometry_msgs/TransformStamped[] transforms"),
];

/// Field type ids of `type_description_interfaces/msg/FieldType` (scalars).
fn primitive_id(name: &str) -> Option<u8> {
    Some(match name {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "char" => 13,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        _ => return None,
    })
}

const NESTED: u8 = 1;
const BOUNDED_STRING: u8 = 21;
/// Added to the element's id for `T[N]`, `T[<=N]` and `T[]`.
const ARRAY: u8 = 48;
const BOUNDED_SEQUENCE: u8 = 96;
const UNBOUNDED_SEQUENCE: u8 = 144;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TypeError {
    #[error("unknown message type `{0}`")]
    Unknown(String),
    #[error("{ty}: line `{line}`: {reason}")]
    Definition { ty: String, line: String, reason: String },
}

struct Field {
    name: String,
    type_id: u8,
    capacity: u64,
    string_capacity: u64,
    nested: String,
}

fn definition(ty: &str) -> Result<&'static str, TypeError> {
    DEFINITIONS.iter().find(|(n, _)| *n == ty).map(|(_, d)| *d).ok_or_else(|| TypeError::Unknown(ty.to_string()))
}

/// `Pose` inside geometry_msgs, or `std_msgs/Header`, as a full `pkg/msg/Name`.
fn qualify(pkg: &str, name: &str) -> String {
    match name.split_once('/') {
        Some((p, n)) => format!("{p}/msg/{n}"),
        None => format!("{pkg}/msg/{name}"),
    }
}

fn parse(ty: &str) -> Result<Vec<Field>, TypeError> {
    let pkg = ty.split('/').next().unwrap_or_default();
    let mut fields = vec![];
    for line in definition(ty)?.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let bad = |reason: &str| TypeError::Definition { ty: ty.to_string(), line: line.to_string(), reason: reason.to_string() };
        let (t, name) = line.split_once(' ').ok_or_else(|| bad("expected `<type> <name>`"))?;
        let (base, suffix, cap) = match t.split_once('[') {
            None => (t, 0, 0),
            Some((b, rest)) => {
                let inner = rest.strip_suffix(']').ok_or_else(|| bad("unclosed ["))?;
                if inner.is_empty() {
                    (b, UNBOUNDED_SEQUENCE, 0)
                } else if let Some(n) = inner.strip_prefix("<=") {
                    (b, BOUNDED_SEQUENCE, n.parse().map_err(|_| bad("bad bound"))?)
                } else {
                    (b, ARRAY, inner.parse().map_err(|_| bad("bad array size"))?)
                }
            }
        };
        let (base, string_capacity) = match base.split_once("<=") {
            Some(("string", n)) => ("bounded_string", n.parse().map_err(|_| bad("bad string bound"))?),
            Some(_) => return Err(bad("only strings take <=")),
            None => (base, 0),
        };
        let (id, nested) = if base == "bounded_string" {
            (BOUNDED_STRING, String::new())
        } else if let Some(id) = primitive_id(base) {
            (id, String::new())
        } else {
            let q = qualify(pkg, base);
            definition(&q)?;
            (NESTED, q)
        };
        fields.push(Field { name: name.trim().to_string(), type_id: id + suffix, capacity: cap, string_capacity, nested });
    }
    Ok(fields)
}

fn json_string(s: &str) -> String {
    serde_json::to_string(s).expect("strings serialise")
}

fn describe(ty: &str, fields: &[Field]) -> String {
    let f: Vec<String> = fields
        .iter()
        .map(|f| {
            format!(
                "{{\"name\": {}, \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": {}}}}}",
                json_string(&f.name),
                f.type_id,
                f.capacity,
                f.string_capacity,
                json_string(&f.nested)
            )
        })
        .collect();
    format!("{{\"type_name\": {}, \"fields\": [{}]}}", json_string(ty), f.join(", "))
}

/// The JSON the hash is taken over.
pub fn type_description_json(ty: &str) -> Result<String, TypeError> {
    let mut seen: BTreeMap<String, Vec<Field>> = BTreeMap::new();
    let mut todo = vec![ty.to_string()];
    while let Some(t) = todo.pop() {
        if seen.contains_key(&t) {
            continue;
        }
        let fields = parse(&t)?;
        todo.extend(fields.iter().filter(|f| !f.nested.is_empty()).map(|f| f.nested.clone()));
        seen.insert(t, fields);
    }
    let main = describe(ty, &seen[ty]);
    let refs: Vec<String> = seen.iter().filter(|(t, _)| t.as_str() != ty).map(|(t, f)| describe(t, f)).collect();
    Ok(format!("{{\"type_description\": {main}, \"referenced_type_descriptions\": [{}]}}", refs.join(", ")))
}

/// `RIHS01_<64 lowercase hex>` of a type.
pub fn rihs01(ty: &str) -> Result<String, TypeError> {
    let digest = Sha256::digest(type_description_json(ty)?.as_bytes());
    Ok(format!("RIHS01_{}", digest.iter().map(|b| format!("{b:02x}")).collect::<String>()))
}

/// `sensor_msgs/msg/LaserScan` -> `sensor_msgs::msg::dds_::LaserScan_`, the type name
/// in rmw_zenoh's key expressions and tokens.
pub fn dds_type_name(ty: &str) -> String {
    let mut parts = ty.split('/');
    let (pkg, kind, name) = (parts.next().unwrap_or(""), parts.next().unwrap_or("msg"), parts.next().unwrap_or(""));
    format!("{pkg}::{kind}::dds_::{name}_")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published Jazzy hashes (shared/design/ros2-zenoh-notes.md); the Python test
    /// checks every type against rosbags' `hash_rihs01` as well.
    #[test]
    fn hashes_match_jazzy() {
        assert_eq!(rihs01("sensor_msgs/msg/LaserScan").unwrap(), "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828");
        assert_eq!(rihs01("geometry_msgs/msg/Twist").unwrap(), "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a");
        assert_eq!(rihs01("nav_msgs/msg/Odometry").unwrap(), "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0");
    }

    #[test]
    fn every_definition_parses() {
        for (ty, _) in DEFINITIONS {
            assert!(rihs01(ty).unwrap().len() == 7 + 64, "{ty}");
        }
        assert_eq!(rihs01("foo_msgs/msg/Bar"), Err(TypeError::Unknown("foo_msgs/msg/Bar".into())));
        assert_eq!(dds_type_name("sensor_msgs/msg/LaserScan"), "sensor_msgs::msg::dds_::LaserScan_");
    }
}
