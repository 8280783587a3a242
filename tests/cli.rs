//! Every entry point, with tiny settings: they run, print what they promise, and
//! refuse bad input with an error that names it.

mod util;

use std::time::Duration;
use util::{free_port, navrl, write_config, Proc};

fn run_ok(args: &[&str]) -> String {
    let out = navrl().args(args).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "navrl {args:?} failed: {text}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn last_json(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {stdout}"))
}

#[test]
fn benches_end_with_a_json_line() {
    let peer = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/peer.yaml");
    let j = last_json(&run_ok(&["bench", "sim", "--world", peer, "--seconds", "0.5", "--json"]));
    assert!(j["steps_per_s"].as_f64().unwrap() > 0.0 && j["beams"] == 180 && j["envs"] == 1);
    let j = last_json(&run_ok(&["bench", "learner", "--hidden", "64", "--seconds", "0.5", "--json"]));
    assert!(j["updates_per_s"].as_f64().unwrap() > 0.0);
    let j = last_json(&run_ok(&["bench", "inference", "--decisions", "2000", "--json"]));
    assert!(j["p50_us"].as_f64().unwrap() > 0.0 && j["p99_us"].as_f64().unwrap() >= j["p50_us"].as_f64().unwrap());
    assert!(j["shield_pass_p50_us"].as_f64().unwrap() > 0.0 && j["shield_blocked_p99_us"].as_f64().unwrap() >= j["shield_blocked_p50_us"].as_f64().unwrap(), "{j}");
    let j = last_json(&run_ok(&["bench", "robot", "--seconds", "2", "--flat-seconds", "1", "--large-hidden", "256", "--json"]));
    assert!(j["loop_p50_us"].as_f64().unwrap() > 0.0 && j["flat_scans_per_s"].as_f64().unwrap() > 0.0 && j["watchdog_max_late_ms"].as_f64().is_some() && j["large_weights_refused"] == 2, "{j}");
    // The machine's share, measured beside it: the transport alone and a bare timer.
    assert!(j["floor_p50_us"].as_f64().unwrap() > 0.0 && j["floor_large_p50_us"].as_f64().unwrap() > 0.0 && j["timer_max_late_ms"].as_f64().is_some(), "{j}");
    // Both 20 Hz phases ran, and the robot installed the first weights and the two
    // deployed-size updates of the 2 seconds.
    assert!(j["loop_large_p50_us"].as_f64().unwrap() > 0.0 && j["weights_installed"] == 3, "{j}");
    let j = last_json(&run_ok(&["bench", "replay", "--seconds", "1", "--json"]));
    assert!(j["ingest_transitions_per_s"].as_f64().unwrap() > 0.0 && j["sample_batches_per_s"].as_f64().unwrap() > 0.0 && j["sample_p99_ms"].as_f64().is_some());
    // The snapshot figure is of a full table of the default capacity.
    assert!(j["snapshot_items"] == 1_000_000 && j["snapshot_bytes"].as_u64().unwrap() > 1_000_000 * 8 * 64 && j["snapshot_encode_ms"].as_f64().is_some(), "{j}");
    // The bench runs on a prioritised table too.
    let j = last_json(&run_ok(&["bench", "replay", "--seconds", "1", "--table", "prioritized", "--json"]));
    assert!(j["table"] == "prioritized" && j["sample_batches_per_s"].as_f64().unwrap() > 0.0, "{j}");
}

/// Every controller of the CSV ran the same episodes: per set, the same (scenario,
/// leg, seed, start pose) in the same order.
fn assert_identical_episodes(csv: &str, controllers: usize) {
    use std::collections::BTreeMap;
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap_or_else(|| panic!("no column {n}"));
    let key = ["scenario", "leg", "seed", "start_x", "start_y", "start_heading"].map(col);
    let mut by: BTreeMap<(String, String), Vec<Vec<String>>> = BTreeMap::new();
    for l in lines {
        let r: Vec<&str> = l.split(',').collect();
        by.entry((r[col("set")].to_string(), r[col("controller")].to_string())).or_default().push(key.iter().map(|&i| r[i].to_string()).collect());
    }
    let sets: std::collections::BTreeSet<&String> = by.keys().map(|k| &k.0).collect();
    for set in sets {
        let runs: Vec<&Vec<Vec<String>>> = by.iter().filter(|(k, _)| &k.0 == set).map(|(_, v)| v).collect();
        assert_eq!(runs.len(), controllers, "set {set}: {} controllers", runs.len());
        assert!(runs.iter().all(|r| *r == runs[0]), "set {set}: the controllers ran different episodes");
        let seeds: std::collections::BTreeSet<&String> = runs[0].iter().map(|k| &k[2]).collect();
        assert_eq!(seeds.len(), runs[0].len(), "set {set}: every episode has its own seed");
    }
}

/// A run on a prioritised table: the learner's priority updates reach the replay
/// server and are applied (its last log line counts them).
#[test]
fn train_on_a_prioritized_table_applies_the_learners_priorities() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "[replay]\ntable = \"prioritized\"\n");
    let out = navrl()
        .args(["train", "--quiet", "--config", cfg.to_str().unwrap(), "--runs-dir", dir.path().to_str().unwrap(), "--name", "per", "--max-updates", "300", "--minutes", "2", "--final-eval-scenarios", "1"])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    let set: u64 = log
        .lines()
        .find_map(|l| l.split("replay: ").nth(1)?.split(" priorities set").next()?.parse().ok())
        .unwrap_or_else(|| panic!("no count of priorities set: {log}"));
    assert!(set >= 256, "{set} priorities set, fewer than one batch: {log}");
}

#[test]
fn train_tiny_then_eval_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "");
    let cfg = cfg.to_str().unwrap();
    let runs = dir.path().to_str().unwrap();
    let mut p = Proc::start({
        let mut c = navrl();
        c.args(["train", "--quiet", "--config", cfg, "--runs-dir", runs, "--name", "tiny", "--max-updates", "300", "--minutes", "2", "--final-eval-scenarios", "1"]);
        c
    });
    assert!(p.finish(Duration::from_secs(150)).success());
    let run = dir.path().join("tiny");
    for f in ["config.toml", "policy.safetensors", "summary.md", "summary.json", "eval_final.csv", "episode.png", "episode.svg", "checkpoints/latest.safetensors"] {
        assert!(run.join(f).exists(), "missing {f}");
    }
    // Two different policies, DWA and the floor on identical episodes: a split and a world, two seeds.
    let csv = dir.path().join("episodes.csv");
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/policies/navrl-full.safetensors");
    let world = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/robot-test.yaml");
    let out = run_ok(&["eval", "--weights", run.join("policy.safetensors").to_str().unwrap(), "--weights", shipped, "--dwa", "--floor", "--scenarios", "1", "--seeds", "2", "--world", world, "--csv", csv.to_str().unwrap()]);
    assert!(out.contains("| dwa |") && out.contains("| tiny/policy |") && out.contains("| navrl-full |") && out.contains("| carrot-follower |"), "{out}");
    let j = last_json(&out);
    assert_eq!(j["sets"]["test"]["dwa"]["episodes"], 24, "{j}");
    assert_eq!(j["sets"]["robot-test"]["random"]["episodes"], 4, "{j}");
    assert_identical_episodes(&std::fs::read_to_string(&csv).unwrap(), 6);
    // The trained policy's episode, animated.
    let ep = dir.path().join("ep");
    run_ok(&["sim", "render", "--animate", "--weights", run.join("policy.safetensors").to_str().unwrap(), "--out", ep.to_str().unwrap()]);
    let gif = std::fs::read(ep.with_extension("gif")).unwrap();
    assert!(gif.starts_with(b"GIF89a") && gif.len() < 8 << 20, "{} bytes", gif.len());
    assert!(ep.with_extension("png").exists() && ep.with_extension("svg").exists());
    // Resume continues from the checkpoint: the update count goes on from 300.
    let mut p = Proc::start({
        let mut c = navrl();
        c.args(["train", "--quiet", "--resume", run.to_str().unwrap(), "--max-updates", "400", "--minutes", "2", "--final-eval-scenarios", "0"]);
        c
    });
    assert!(p.finish(Duration::from_secs(150)).success());
    let stopped = p.json("event", "stopped");
    assert_eq!(stopped["updates"].as_u64().unwrap(), 400, "{stopped}");
}

/// `sim render` and `bench sim` take what `navrl eval --world` takes: a ROS map_server
/// YAML alone, not only a world file.
#[test]
fn render_bench_sim_and_sim_robot_take_a_ros_map_alone() {
    let dir = tempfile::tempdir().unwrap();
    let map = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/maps/tb3_sandbox.yaml");
    let ep = dir.path().join("tb3");
    run_ok(&["sim", "render", "--world", map, "--leg", "1", "--out", ep.to_str().unwrap()]);
    assert!(ep.with_extension("png").exists() && ep.with_extension("svg").exists());
    let j = last_json(&run_ok(&["bench", "sim", "--world", map, "--seconds", "0.3", "--json"]));
    assert!(j["steps_per_s"].as_f64().unwrap() > 0.0, "{j}");
    // With no robot on the network, `sim robot` gets as far as waiting for its first
    // command: the map loaded and its episodes were scheduled.
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let out = navrl().args(["sim", "robot", "--world", map, "--wait-s", "0.5", "--listen", &ep]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no velocity command within"), "{err}");
}

/// `sim generate --pillar-grids` writes the training layouts `rollout.pool.pillar_grids`
/// gives, and refuses them for the test split, which never has them.
#[test]
fn sim_generate_writes_training_layouts_with_pillar_lattices() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    // A lattice's pillars share one drawn radius; no other circles do.
    let lattices = |grids: &str| {
        run_ok(&["sim", "generate", "--split", "train", "--pillar-grids", grids, "--out", out]);
        let text = std::fs::read_to_string(dir.path().join("train-0.yaml")).unwrap();
        let world = navrl_sim::WorldFile::parse(&text, "train-0.yaml").unwrap();
        let radii: Vec<u32> = world.statics.iter().filter_map(|s| if let navrl_sim::scenario::StaticSpec::Circle { radius, .. } = s { Some(radius.to_bits()) } else { None }).collect();
        let mut distinct = radii.clone();
        distinct.sort_unstable();
        distinct.dedup();
        distinct.iter().filter(|r| radii.iter().filter(|x| x == r).count() >= 6).count()
    };
    assert_eq!((lattices("0"), lattices("2")), (0, 2), "lattices of 6 or 9 pillars in train-0.yaml");
    let bad = navrl().args(["sim", "generate", "--split", "test", "--pillar-grids", "1", "--out", out]).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--pillar-grids"));
}

#[test]
fn an_episode_budget_stops_training_and_paces_validation() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "[run]\nmax_episodes = 150\n[learner]\neval_every_env_steps = 0\neval_every_episodes = 20\neval_scenarios = 1\n");
    let mut p = Proc::start({
        let mut c = navrl();
        c.args(["train", "--quiet", "--config", cfg.to_str().unwrap(), "--runs-dir", dir.path().to_str().unwrap(), "--name", "ep", "--minutes", "3", "--final-eval-scenarios", "0"]);
        c
    });
    assert!(p.finish(Duration::from_secs(200)).success());
    let stopped = p.json("event", "stopped");
    assert!(stopped["stopped_by"].as_str().unwrap().starts_with("episode budget"), "{stopped}");
    // Validation came at most once per 20 episodes, as counted from the workers' stats
    // (each second): at the first update past each multiple of 20 that the count crossed,
    // so a count that jumps past two multiples during an evaluation gets one.
    let csv = std::fs::read_to_string(dir.path().join("ep/eval.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "episodes").unwrap();
    let val: Vec<u64> = csv.lines().skip(1).filter(|l| l.starts_with("val,")).map(|l| l.split(',').nth(col).unwrap().parse().unwrap()).collect();
    assert!(!val.is_empty() && val.windows(2).all(|w| w[1] / 20 > w[0] / 20) && val[0] >= 20, "validation at episodes {val:?}");
}

#[test]
fn bad_input_is_refused_with_a_named_error() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[ddpg]\ngamma = 2.0\n").unwrap();
    let out = navrl().args(["train", "--config", bad.to_str().unwrap(), "--runs-dir", dir.path().to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("ddpg.gamma") && err.contains("bad.toml"), "{err}");
    let world = dir.path().join("w.yaml");
    std::fs::write(&world, "bounds: [[0, 0], [5, 5]]\nstart: [1, 1]\ngoals: [[4, 4]]\nstatics:\n  - {type: circle, center: [2, 2], radius: -1}\n").unwrap();
    let out = navrl().args(["bench", "sim", "--seconds", "0.1", "--world", world.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("statics[0].radius") && err.contains("w.yaml"), "{err}");
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not weights").unwrap();
    let out = navrl().args(["eval", "--weights", junk.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("junk.safetensors"));
    // The robot refuses a bad policy file and a bad [robot] or [ros] section by name.
    let out = navrl().args(["robot", "--weights", junk.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("junk.safetensors"));
    for (text, key) in [("[robot]\ncontrol_period = -1.0\n", "robot.control_period"), ("[ros]\nnamespace = \"robot1\"\n", "ros.namespace"), ("[robot]\nstale_ms = 0\n", "robot.stale_ms")] {
        std::fs::write(&bad, text).unwrap();
        let out = navrl().args(["robot", "--config", bad.to_str().unwrap()]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(key), "{key}: {err}");
    }
    let out = navrl().args(["sim", "robot"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--world"));
    let out = navrl().args(["sim", "robot", "--world", world.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("w.yaml"));
}

/// `navrl eval --shield` adds each policy's `+shield` row on the same episodes, with
/// what the shield replaced, and refuses a bad setting by the flag's name.
#[test]
fn eval_shield_adds_a_shielded_row_on_the_same_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/policies/navrl-full.safetensors");
    let csv = dir.path().join("ep.csv");
    let j = last_json(&run_ok(&["eval", "--weights", shipped, "--shield", "--scenarios", "2", "--csv", csv.to_str().unwrap()]));
    let test = &j["sets"]["test"];
    assert!(test["navrl-full"]["episodes"] == 24 && test["navrl-full+shield"]["episodes"] == 24, "{j}");
    let r = &j["shield"]["replaced"]["test"]["navrl-full+shield"];
    assert!(r["actions"].as_u64().unwrap() > 0 && r["replaced"].as_u64().unwrap() <= r["actions"].as_u64().unwrap(), "{j}");
    assert_eq!(j["shield"]["config"]["margin"].as_f64().unwrap() as f32, 0.05);
    // The same seeds and starts for both rows.
    let text = std::fs::read_to_string(&csv).unwrap();
    let episodes = |row: &str| -> Vec<String> { text.lines().filter(|l| l.starts_with(&format!("{row},"))).map(|l| l.split(',').skip(2).take(6).collect::<Vec<_>>().join(",")).collect() };
    assert_eq!(episodes("navrl-full"), episodes("navrl-full+shield"));
    assert_eq!(episodes("navrl-full").len(), 24);
    let out = navrl().args(["eval", "--weights", shipped, "--shield", "--scenarios", "1", "--shield-margin", "2"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--shield-margin"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `navrl eval --period/--v-max/--v-min` drive every episode at those settings: the
/// CSV's time per step is the period, the mean speed stays under the limit, and a
/// reverse limit above 0 is refused by the flag's name.
#[test]
fn eval_overrides_drive_every_episode_at_the_given_settings() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/policies/navrl-full.safetensors");
    let world = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/robot-test.yaml");
    let rows = |extra: &[&str], name: &str| -> Vec<(f64, f64, f64)> {
        let csv = dir.path().join(name);
        let mut args = vec!["eval", "--weights", shipped, "--split", "none", "--world", world, "--seeds", "2", "--csv", csv.to_str().unwrap()];
        args.extend_from_slice(extra);
        run_ok(&args);
        let text = std::fs::read_to_string(&csv).unwrap();
        let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
        let (steps, time, length) = (col("steps"), col("time_s"), col("path_length"));
        text.lines().skip(1).map(|l| {
            let r: Vec<&str> = l.split(',').collect();
            (r[steps].parse().unwrap(), r[time].parse().unwrap(), r[length].parse().unwrap())
        }).collect()
    };
    for (extra, period) in [(&[][..], 0.05), (&["--period", "0.1"][..], 0.1)] {
        let r = rows(extra, &format!("p{period}.csv"));
        assert!(!r.is_empty() && r.iter().all(|(s, t, _)| (t / s - period).abs() < 1e-3), "{extra:?}: {r:?}");
    }
    let slow = rows(&["--v-max", "0.3", "--v-min", "0"], "slow.csv");
    assert!(!slow.is_empty() && slow.iter().all(|(_, t, l)| l / t <= 0.3 + 1e-3), "{slow:?}");
    let out = navrl().args(["eval", "--weights", shipped, "--split", "none", "--world", world, "--v-min", "0.5"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--v-min"), "{}", String::from_utf8_lossy(&out.stderr));
}
