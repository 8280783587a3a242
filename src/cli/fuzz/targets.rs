//! What is fuzzed: every decoder that takes bytes from the network or a file, each
//! followed by what its consumer does next with an accepted value, so that a value
//! the decoder lets through cannot panic one step later either.

use super::Outcome;
use navrl_inference::controller::Observation;
use navrl_inference::inputs::{self, Odom, Plan, Scan};
use navrl_inference::{Controller, RobotConfig};
use navrl_policy::{Arch, Bundle, Ddpg, Policy, Ppo};
use navrl_proto::{decode, encode, Command, Dims, PriorityUpdate, SampleBatch, SampleRequest, SensorFrame, Stats, TableKind, TransitionBatch, Weights, F32s};
use navrl_replay::persist::Persistence;
use navrl_replay::{ReplayConfig, ReplayState};
use navrl_ros2::msg as ros;
use std::path::{Path, PathBuf};

/// Dimensions of every message in the fuzzer's world (small, so that mutations hit
/// structure rather than floats).
const D: Dims = Dims { obs_dim: 6, act_dim: 2 };

pub struct Target {
    pub name: &'static str,
    pub about: &'static str,
    /// Text inputs get dictionary mutations.
    pub text: bool,
    pub seeds: fn() -> Vec<Vec<u8>>,
    pub run: fn(&mut Ctx, &[u8]) -> Outcome,
}

/// Scratch state shared by one target's runs: a directory for file decoders, a small
/// policy for the consumers that act.
pub struct Ctx {
    dir: tempfile::TempDir,
    policy: Policy,
}

impl Ctx {
    pub fn new() -> anyhow::Result<Ctx> {
        Ok(Ctx { dir: tempfile::tempdir()?, policy: Policy::from_bundle(&small_policy(), None).map_err(|e| anyhow::anyhow!("the fuzzer's policy: {e}"))? })
    }

    /// An empty scratch directory.
    fn fresh(&self, name: &str) -> PathBuf {
        let d = self.dir.path().join(name);
        let _ = std::fs::remove_dir_all(&d);
        let _ = std::fs::create_dir_all(&d);
        d
    }
}

pub fn all() -> Vec<Target> {
    vec![
        Target { name: "wire", about: "every navrl message kind, then its consumer's next step", text: false, seeds: wire_seeds, run: wire },
        Target { name: "replay", about: "transition batches and sample requests into a replay server's state", text: false, seeds: replay_seeds, run: replay },
        Target { name: "snapshot", about: "replay snapshot bodies (checksum fixed up), restored and sampled", text: false, seeds: snapshot_seeds, run: snapshot },
        Target { name: "log", about: "replay write-ahead logs (odd first byte: checksums fixed up), replayed", text: false, seeds: log_seeds, run: log },
        Target { name: "weights", about: "safetensors weights and checkpoints: policy, DDPG and PPO resume", text: false, seeds: weights_seeds, run: weights },
        Target { name: "world", about: "world YAML, validated and built (maps, planner)", text: true, seeds: world_seeds, run: world },
        Target { name: "map", about: "ROS map YAML beside a PGM, and PGM images alone", text: true, seeds: map_seeds, run: map },
        Target { name: "pgm", about: "PGM images (P5 and P2)", text: false, seeds: pgm_seeds, run: pgm },
        Target { name: "config", about: "navrl's TOML configuration", text: true, seeds: config_seeds, run: config },
        Target { name: "ros", about: "ROS 2 CDR (LaserScan, Odometry, TF, Path, PoseStamped), attachments, liveliness tokens, then the robot's conversions", text: false, seeds: ros_seeds, run: ros_msg },
    ]
}

fn e(x: impl std::fmt::Display) -> String {
    x.to_string()
}

fn small_arch() -> Arch {
    Arch { hidden: 8, latent: 4, ..Arch::default() }
}

fn small_policy() -> Bundle {
    Ddpg::new(small_arch(), Default::default(), 1).export_policy(1)
}

fn batch(worker: &str, epoch: u64, first: u64, n: usize) -> TransitionBatch {
    let v = |k: usize| F32s((0..k).map(|i| (i % 7) as f32 * 0.25).collect());
    TransitionBatch {
        worker: worker.into(),
        epoch,
        floor: 0,
        obs_dim: D.obs_dim as u32,
        act_dim: 2,
        seq: (first..first + n as u64).collect(),
        policy_version: vec![1; n],
        env_slot: vec![0; n],
        step: vec![0; n],
        obs: v(n * D.obs_dim),
        next_obs: v(n * D.obs_dim),
        action: v(2 * n),
        prev_action: v(2 * n),
        reward: v(n),
        done: vec![0; n],
        truncated: vec![0; n],
        logp: F32s::default(),
        ..Default::default()
    }
}

fn frame() -> SensorFrame {
    SensorFrame { stamp_ns: 5, pose: [1.0, 2.0, 0.3], velocity: [0.2, 0.0], goal: [3.0, 1.0], angle_min: -3.1, angle_increment: 0.1745, range_min: 0.1, range_max: 10.0, ranges: F32s(vec![2.5; 36]), reset: false }
}

fn wire_seeds() -> Vec<Vec<u8>> {
    let n = 2;
    let v = |k: usize| F32s(vec![0.5; k]);
    let sample = SampleBatch { obs_dim: D.obs_dim as u32, act_dim: 2, table_size: 9, inserted: 9, obs: v(n * D.obs_dim), next_obs: v(n * D.obs_dim), action: v(2 * n), prev_action: v(2 * n), reward: v(n), done: vec![0; n], truncated: vec![0; n], logp: F32s::default(), policy_version: vec![1; n], stream: vec![3; n], step: vec![0; n], ..Default::default() };
    let mut replay = navrl_proto::ReplayStats { size: 4, inserted: 4, accepting: true, ..Default::default() };
    replay.origins.push(navrl_proto::OriginStats { worker: "w1".into(), epoch: 1, watermark: 4, inserted: 4, ..Default::default() });
    replay.rejected.push(("malformed".into(), 2));
    vec![
        encode(&batch("w1", 1, 0, 3)),
        encode(&SampleRequest { batch: 4, table: TableKind::Uniform, seed: Some(1), wait_for_inserted: 0 }),
        encode(&sample),
        encode(&navrl_learner::core::bundle_to_weights("fuzz", &small_policy())),
        encode(&Stats::Replay(replay)),
        encode(&Stats::Worker(navrl_proto::WorkerStats { worker: "w1".into(), epoch: 1, env_steps: 5, ..Default::default() })),
        encode(&Stats::Learner(navrl_proto::LearnerStats { updates: 3, version: 2, ..Default::default() })),
        encode(&Stats::Robot(navrl_proto::RobotStats { robot: "r1".into(), ..Default::default() })),
        encode(&frame()),
        encode(&Command { stamp_ns: 5, v: 0.1, w: 0.0, policy_version: 1, safe_stop: false, reason: String::new() }),
        encode(&PriorityUpdate { key: vec![0, 2, 9], priority: F32s(vec![0.5, 2.0, 0.0]) }),
    ]
}

/// Runs the robot's decision on a scan, as `navrl robot` does.
fn decide(ctx: &mut Ctx, scan: &Scan, pose: [f32; 3], velocity: [f32; 2], goal: [f32; 2]) -> String {
    let mut c = Controller::new(RobotConfig::default());
    c.set_policy(ctx.policy.clone());
    match c.decide(&Observation { pose, velocity, goal, target: goal, scan, reset: true }) {
        Ok(_) => "command".into(),
        Err(s) => s.label().into(),
    }
}

fn wire(ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let kind = navrl_proto::peek_kind(b).map_err(e)?;
    Ok(match kind {
        navrl_proto::Kind::Transitions => format!("{kind:?} {}", decode::<TransitionBatch>(b, &D).map_err(e)?.len()),
        navrl_proto::Kind::SampleRequest => format!("{kind:?} {:?}", decode::<SampleRequest>(b, &D).map_err(e)?.table),
        navrl_proto::Kind::SampleBatch => format!("{kind:?} {}", decode::<SampleBatch>(b, &D).map_err(e)?.len()),
        navrl_proto::Kind::Weights => {
            // As a worker and a robot take them (signatures aside: tried in auth's tests).
            let w = decode::<Weights>(b, &D).map_err(e)?;
            navrl_proto::Trust::Anyone.check(&w).map_err(e)?;
            let bundle = Bundle::from_parts(w.meta, w.tensors.into_iter().map(|t| (t.name, t.shape.iter().map(|d| *d as usize).collect(), t.data.0)));
            let p = Policy::from_bundle(&bundle, None).map_err(e)?;
            ctx.policy = p;
            let f = frame();
            let (scan, odom, goal) = inputs::from_frame(&f, &RobotConfig::default())?;
            let r = decide(ctx, &scan, [odom.pose.x as f32, odom.pose.y as f32, odom.pose.yaw as f32], [odom.v, odom.w], goal);
            ctx.policy = Policy::from_bundle(&small_policy(), None).map_err(e)?;
            format!("weights: {r}")
        }
        navrl_proto::Kind::Stats => match decode::<Stats>(b, &D).map_err(e)? {
            Stats::Replay(r) => format!("replay stats {}", r.origins.len()),
            Stats::Learner(_) => "learner stats".into(),
            Stats::Worker(_) => "worker stats".into(),
            Stats::Robot(_) => "robot stats".into(),
        },
        navrl_proto::Kind::SensorFrame => {
            let f = decode::<SensorFrame>(b, &D).map_err(e)?;
            let (scan, odom, goal) = inputs::from_frame(&f, &RobotConfig::default())?;
            format!("frame: {}", decide(ctx, &scan, [odom.pose.x as f32, odom.pose.y as f32, odom.pose.yaw as f32], [odom.v, odom.w], goal))
        }
        navrl_proto::Kind::Command => format!("command {}", decode::<Command>(b, &D).map_err(e)?.safe_stop),
        navrl_proto::Kind::Priorities => {
            // As a prioritised table takes them, then samples.
            let u = decode::<PriorityUpdate>(b, &D).map_err(e)?;
            let (mut st, _) = ReplayState::open(ReplayConfig { table: "prioritized".into(), ..replay_cfg(None) }, D, 1)?;
            st.offer(Some("w0"), &encode(&batch("w0", 1, 0, 5)));
            st.drain_pending();
            let applied = st.prioritize(&u)?;
            let got = st.try_sample(&SampleRequest { batch: 4, table: TableKind::Prioritized, seed: Some(1), wait_for_inserted: 0 }).map(|s| s.len()).unwrap_or(0);
            format!("priorities: {} applied, sampled {got}", applied.min(5))
        }
    })
}

fn replay_cfg(dir: Option<PathBuf>) -> ReplayConfig {
    ReplayConfig { capacity: 64, data_dir: dir, fsync: false, ..ReplayConfig::default() }
}

fn replay_seeds() -> Vec<Vec<u8>> {
    // A script: records [key byte][len u16][payload]; key 0-3 picks the worker key.
    let mut s = vec![];
    for (k, p) in [(0u8, encode(&batch("w0", 1, 0, 3))), (0, encode(&batch("w0", 1, 3, 2))), (1, encode(&batch("w1", 2, 0, 4))), (2, encode(&SampleRequest { batch: 4, table: TableKind::Uniform, seed: Some(2), wait_for_inserted: 3 }))] {
        s.push(k);
        s.extend_from_slice(&(p.len() as u16).to_le_bytes());
        s.extend_from_slice(&p);
    }
    vec![s]
}

/// Feeds a script of batches and requests to a fresh in-memory replay state.
fn replay(_ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let (mut st, _) = ReplayState::open(replay_cfg(None), D, 1)?;
    let mut at = 0;
    let mut outcomes = vec![];
    while at + 3 <= b.len() {
        let key = b[at] % 4;
        let len = u16::from_le_bytes([b[at + 1], b[at + 2]]) as usize;
        let Some(p) = b.get(at + 3..at + 3 + len) else { break };
        at += 3 + len;
        if key == 2 {
            let req = decode::<SampleRequest>(p, &D).map_err(e)?;
            if let Some(why) = st.impossible(&req) {
                outcomes.push(format!("impossible: {why}"));
            } else {
                outcomes.push(format!("sample {}", st.try_sample(&req).map(|s| s.len()).unwrap_or(0)));
            }
        } else {
            match st.offer(Some(["w0", "w1", "", "w3"][key as usize]), p) {
                navrl_replay::state::Offer::Rejected(err) => outcomes.push(err.reason().into()),
                o => outcomes.push(format!("{o:?}")),
            }
            st.drain_pending();
        }
    }
    let s = st.stats();
    Ok(format!("{} | size {} origins {}", outcomes.join(","), s.size.min(1), s.origins.len()))
}

/// A replay data directory with content, and the snapshot body it holds.
fn filled_dir() -> Option<(tempfile::TempDir, Vec<u8>)> {
    let d = tempfile::tempdir().ok()?;
    let (mut st, _) = ReplayState::open(replay_cfg(Some(d.path().to_path_buf())), D, 1).ok()?;
    st.offer(Some("w0"), &encode(&batch("w0", 1, 0, 5)));
    let mut bad = batch("w1", 2, 0, 2);
    bad.obs.0[0] = f32::NAN;
    st.offer(Some("w1"), &encode(&bad));
    let (_, body) = st.snapshot_body()?;
    st.offer(Some("w0"), &encode(&batch("w0", 1, 5, 3)));
    st.sync().ok()?;
    Some((d, body))
}

fn snapshot_seeds() -> Vec<Vec<u8>> {
    filled_dir().map(|(_, b)| vec![b]).unwrap_or_default()
}

fn restored(dir: &Path) -> Outcome {
    let (mut st, report) = ReplayState::open(replay_cfg(Some(dir.to_path_buf())), D, 1)?;
    let got = st.try_sample(&SampleRequest { batch: 4, table: TableKind::Uniform, seed: Some(3), wait_for_inserted: 0 }).map(|b| b.len()).unwrap_or(0);
    let s = st.stats();
    let first = report.problems.first().map(|p| p.to_string()).unwrap_or_default();
    Ok(format!("restored {:?} {} problems ({first}), sampled {}, origins {}", report.snapshot, report.problems.len().min(2), got.min(1), s.origins.len().min(2)))
}

fn snapshot(ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let d = ctx.fresh("snapshot");
    Persistence::write_snapshot(&d, 0, b).map_err(e)?;
    restored(&d)
}

fn log_seeds() -> Vec<Vec<u8>> {
    let Some((d, _)) = filled_dir() else { return vec![] };
    let mut out = vec![];
    for e in std::fs::read_dir(d.path()).into_iter().flatten().flatten() {
        if e.file_name().to_string_lossy().starts_with("log-") {
            if let Ok(b) = std::fs::read(e.path()) {
                if !b.is_empty() {
                    out.push([&[1u8][..], &b].concat());
                }
            }
        }
    }
    out
}

/// Fixes up each record's checksum, as far as the lengths go.
fn refit(mut b: Vec<u8>) -> Vec<u8> {
    let mut at = 0;
    while at + 8 <= b.len() {
        let len = u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = at.checked_add(8 + len).filter(|e| *e <= b.len()) else { break };
        let crc = crc32fast::hash(&b[at + 8..end]);
        b[at + 4..at + 8].copy_from_slice(&crc.to_le_bytes());
        at = end;
    }
    b
}

fn log(ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let Some((&mode, body)) = b.split_first() else { return Err("empty".into()) };
    let d = ctx.fresh("log");
    let body = if mode % 2 == 1 { refit(body.to_vec()) } else { body.to_vec() };
    std::fs::write(navrl_replay::wal::log_path(&d, 0), body).map_err(e)?;
    restored(&d)
}

fn weights_seeds() -> Vec<Vec<u8>> {
    let a = small_arch();
    let ppo = Arch { variant: navrl_policy::Variant::Ppo, ..a.clone() };
    vec![small_policy().to_safetensors(), Ddpg::new(a, Default::default(), 2).export_checkpoint(3, &[("updates", "7".into())]).to_safetensors(), Ppo::new(ppo, Default::default(), 2).export_checkpoint(3, &[]).to_safetensors()]
}

fn weights(ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let bundle = Bundle::from_safetensors(b).map_err(e)?;
    let mut out = vec![];
    match Policy::from_bundle(&bundle, None) {
        Ok(mut p) => {
            let z = vec![0.1; p.arch.zdim()];
            let a = p.decide(&z, [0.0; 2]);
            out.push(format!("policy acts {}", a.iter().all(|x| x.is_finite())));
            std::mem::swap(&mut ctx.policy, &mut p);
            let f = frame();
            let (scan, odom, goal) = inputs::from_frame(&f, &RobotConfig::default())?;
            out.push(decide(ctx, &scan, [odom.pose.x as f32, odom.pose.y as f32, odom.pose.yaw as f32], [odom.v, odom.w], goal));
            std::mem::swap(&mut ctx.policy, &mut p);
        }
        Err(err) => out.push(format!("policy: {err}")),
    }
    let expect = bundle.arch(None).map_err(e)?;
    if expect.variant.is_ppo() {
        out.push(Ppo::from_checkpoint(&bundle, &expect).map(|_| "ppo resumes".to_string()).unwrap_or_else(|err| format!("ppo: {err}")));
    } else {
        out.push(Ddpg::from_checkpoint(&bundle, &expect).map(|_| "ddpg resumes".to_string()).unwrap_or_else(|err| format!("ddpg: {err}")));
    }
    Ok(out.join("; "))
}

/// The repository's worlds directory (maps resolve against it), when run from the repo.
fn worlds_dir() -> PathBuf {
    PathBuf::from("worlds")
}

fn world_seeds() -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = std::fs::read_dir(worlds_dir()).into_iter().flatten().flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "yaml")).filter_map(|p| std::fs::read(p).ok()).collect();
    for (split, i) in [(navrl_sim::scenario::generator::Split::Train, 0), (navrl_sim::scenario::generator::Split::Test, 3)] {
        if let Ok(s) = navrl_sim::scenario::generator::generate(split, i) {
            out.push(s.spec.to_yaml().into_bytes());
        }
    }
    out.push(navrl_sim::scenario::field::field_world().to_yaml().into_bytes());
    out
}

fn world(_ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let text = std::str::from_utf8(b).map_err(e)?;
    let wf = navrl_sim::scenario::file::WorldFile::parse(text, "fuzz.yaml").map_err(e)?;
    let s = navrl_sim::scenario::Scenario::build(wf, &worlds_dir(), "fuzz.yaml").map_err(e)?;
    Ok(format!("world of {} legs", s.spec.goals.len().min(3)))
}

fn map_seeds() -> Vec<Vec<u8>> {
    let d = worlds_dir().join("maps");
    std::fs::read_dir(&d).into_iter().flatten().flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "yaml")).filter_map(|p| std::fs::read(p).ok()).collect()
}

/// A map YAML, with its `image:` resolved beside a small valid PGM.
fn map(ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let d = ctx.fresh("map");
    let text = String::from_utf8_lossy(b);
    let image = text.lines().find_map(|l| l.trim().strip_prefix("image:")).map(|s| s.trim().trim_matches(|c| c == '"' || c == '\'').to_string()).unwrap_or_default();
    if !image.is_empty() && !image.contains('/') && !image.contains("..") {
        let _ = std::fs::write(d.join(&image), b"P5\n8 6\n255\n".iter().copied().chain((0..48).map(|i| if i % 7 == 0 { 0u8 } else { 254 })).collect::<Vec<u8>>());
    }
    let p = d.join("map.yaml");
    std::fs::write(&p, b).map_err(e)?;
    let m = navrl_sim::rosmap::OccupancyMap::load(&p).map_err(e)?;
    Ok(format!("map {} rectangles", m.rectangles(|c| c == navrl_sim::rosmap::Cell::Occupied).len().min(1)))
}

fn pgm_seeds() -> Vec<Vec<u8>> {
    let d = worlds_dir().join("maps");
    let mut out: Vec<Vec<u8>> = std::fs::read_dir(&d).into_iter().flatten().flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "pgm")).filter_map(|p| std::fs::read(p).ok()).filter(|b| b.len() < super::mutate::MAX_LEN).collect();
    out.push(b"P2\n# ascii\n3 2\n65535\n0 100 65535\n7 8 9\n".to_vec());
    out.push(b"P5\n2 2\n255\n\x00\x10\x20\xff".to_vec());
    out
}

fn pgm(_ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let p = navrl_sim::rosmap::Pgm::parse(b)?;
    Ok(format!("pgm maxval {}", p.maxval > 255))
}

fn config_seeds() -> Vec<Vec<u8>> {
    let mut out = vec![crate::cli::config::NavrlConfig::default().to_toml().into_bytes()];
    if let Ok(b) = std::fs::read("configs/default.toml") {
        out.push(b);
    }
    out
}

fn config(_ctx: &mut Ctx, b: &[u8]) -> Outcome {
    let text = std::str::from_utf8(b).map_err(e)?;
    let c = crate::cli::config::NavrlConfig::parse(text, "fuzz.toml").map_err(|err| format!("{err:#}"))?;
    Ok(format!("config {}", c.arch.variant.name()))
}

fn ros_seeds() -> Vec<Vec<u8>> {
    use navrl_ros2::cdr::encode as cdr;
    let h = ros::Header { stamp: ros::Time { sec: 5, nanosec: 7 }, frame_id: "base_scan".into() };
    let scan = ros::LaserScan { header: h.clone(), angle_min: -3.1, angle_max: 3.1, angle_increment: 0.1745, range_min: 0.1, range_max: 10.0, ranges: vec![2.0; 36], ..Default::default() };
    let odom = ros::Odometry { header: ros::Header { frame_id: "odom".into(), ..h.clone() }, child_frame_id: "base_link".into(), ..Default::default() };
    let pose = ros::PoseStamped { header: ros::Header { frame_id: "map".into(), ..h.clone() }, ..Default::default() };
    let path = ros::Path { header: pose.header.clone(), poses: vec![pose.clone(), pose.clone()] };
    let tf = ros::TfMessage { transforms: vec![ros::TransformStamped { header: pose.header.clone(), child_frame_id: "odom".into(), ..Default::default() }] };
    let att = navrl_ros2::attachment::Attachment { sequence_number: 3, source_timestamp_ns: 9, gid: [7; 16] }.encode().to_vec();
    let token = b"@ros2_lv/0/0123456789abcdef0123456789abcdef/0/11/MP/%/%/navrl/%cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a/::,10:,:,:,,".to_vec();
    [(0u8, cdr(&scan)), (1, cdr(&odom)), (2, cdr(&tf)), (3, cdr(&path)), (4, cdr(&pose)), (5, att), (6, token)].into_iter().map(|(k, b)| [&[k][..], &b].concat()).collect()
}

fn ros_msg(ctx: &mut Ctx, b: &[u8]) -> Outcome {
    use navrl_ros2::cdr::decode as cdr;
    let Some((&k, body)) = b.split_first() else { return Err("empty".into()) };
    let cfg = RobotConfig::default();
    let limit = 1 << 20;
    Ok(match k % 7 {
        0 => {
            let scan = Scan::from_ros(&cdr::<ros::LaserScan>(body, limit).map_err(e)?, &cfg)?;
            format!("scan: {}", decide(ctx, &scan, [0.0; 3], [0.0; 2], [1.0, 0.0]))
        }
        1 => format!("odom {}", Odom::from_ros(&cdr::<ros::Odometry>(body, limit).map_err(e)?)?.frame.len().min(1)),
        2 => format!("tf {}", inputs::transforms_from_ros(&cdr::<ros::TfMessage>(body, limit).map_err(e)?, &cfg)?.len().min(1)),
        3 => format!("plan {:?}", Plan::from_ros(&cdr::<ros::Path>(body, limit).map_err(e)?, &cfg)?.target().map(|v| v.is_finite())),
        4 => format!("goal {}", Plan::goal_from_ros(&cdr::<ros::PoseStamped>(body, limit).map_err(e)?)?.0.len().min(1)),
        5 => format!("attachment {}", navrl_ros2::attachment::Attachment::decode(body).map_err(e)?.sequence_number.signum()),
        _ => format!("token {:?}", navrl_ros2::names::Token::parse(std::str::from_utf8(body).map_err(e)?).map_err(e)?.kind),
    })
}
