//! `navrl train` writes TensorBoard event files under runs/<name>/tb/, and the
//! `tensorboard` package's own reader (EventAccumulator) finds in them the scalars
//! with their steps and values, the encoder's gate histogram and the config text.
//! The new best policy's animation (best.gif) is there too.

mod util;

use std::process::Command;
use util::{navrl, tb_python, write_config, Proc};

const READ: &str = r#"
import json, sys
from tensorboard.backend.event_processing import event_accumulator as ea
acc = ea.EventAccumulator(sys.argv[1], size_guidance={ea.SCALARS: 0, ea.HISTOGRAMS: 0, ea.TENSORS: 0})
acc.Reload()
tags = acc.Tags()
out = {
    "scalars": {t: [[e.step, e.value] for e in acc.Scalars(t)] for t in tags["scalars"]},
    "histograms": {t: [[e.step, e.histogram_value.num, e.histogram_value.min, e.histogram_value.max] for e in acc.Histograms(t)] for t in tags["histograms"]},
    "texts": {t: [e.tensor_proto.string_val[0].decode() for e in acc.Tensors(t)] for t in tags["tensors"]},
}
print(json.dumps(out))
"#;

#[test]
fn tensorboard_reads_the_learner_scalars_histograms_and_config() {
    let py = tb_python();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "[learner]\neval_every_env_steps = 4000\neval_scenarios = 1\n");
    let mut c = navrl();
    c.args(["train", "--quiet", "--max-updates", "3000", "--minutes", "3", "--final-eval-scenarios", "0", "--name", "tb"]);
    c.arg("--config").arg(&cfg).arg("--runs-dir").arg(dir.path());
    let mut p = Proc::start(c);
    assert!(p.finish(std::time::Duration::from_secs(240)).success(), "navrl train failed");
    let csv = std::fs::read_to_string(dir.path().join("tb/train.csv")).unwrap();
    let tb = dir.path().join("tb/tb");
    assert_eq!(std::fs::read_dir(&tb).unwrap().count(), 1, "one event file");
    let out = Command::new(&py).args(["-c", READ]).arg(&tb).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let s = &j["scalars"];
    for tag in ["loss/critic", "loss/actor", "q/mean", "perf/updates_per_s", "perf/env_steps_per_s", "replay/size", "policy/lag_versions", "val/success_rate", "test/success_rate", "test/collision_rate", "test/spl", "train/success_rate", "train/return"] {
        assert!(s[tag].as_array().is_some_and(|v| !v.is_empty()), "no scalar {tag}: {s}");
    }
    // The losses are train.csv's, row by row (every 1000 updates), at increasing env steps.
    // The training episodes' two columns are empty until a worker has finished an episode.
    assert!(csv.starts_with("updates,env_steps,wall_s,updates_per_s,critic_loss,actor_loss,q_mean,staleness,train_success,train_return\n"), "{csv}");
    let rows: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|x| if x.is_empty() { f64::NAN } else { x.parse().unwrap() }).collect()).collect();
    let critic = s["loss/critic"].as_array().unwrap();
    assert_eq!(critic.len(), rows.len(), "{critic:?} against {csv}");
    for (e, r) in critic.iter().zip(&rows) {
        assert_eq!(e[0].as_f64().unwrap(), r[1], "step is the env steps of train.csv's row");
        assert!((e[1].as_f64().unwrap() - r[4]).abs() <= 1e-4 * r[4].abs().max(1.0), "critic loss {e} against {r:?}");
    }
    // The training episodes' success: train.csv's filled rows, at the same steps.
    let filled: Vec<&Vec<f64>> = rows.iter().filter(|r| !r[8].is_nan()).collect();
    let train = s["train/success_rate"].as_array().unwrap();
    assert_eq!(train.len(), filled.len(), "{train:?} against {csv}");
    for (e, r) in train.iter().zip(&filled) {
        assert_eq!(e[0].as_f64().unwrap(), r[1], "{e} against {r:?}");
        assert!((e[1].as_f64().unwrap() - r[8]).abs() <= 1e-4 && (0.0..=1.0).contains(&r[8]), "{e} against {r:?}");
    }
    let upd = s["perf/updates"].as_array().unwrap();
    assert_eq!(upd.last().unwrap()[1], 3000.0, "{upd:?}");
    assert!(critic.windows(2).all(|w| w[0][0].as_f64() <= w[1][0].as_f64()), "steps increase");
    for e in s["test/success_rate"].as_array().unwrap() {
        assert!((0.0..=1.0).contains(&e[1].as_f64().unwrap()));
    }
    // Sigmoid gates: in (0, 1), 16 latent x 256 per update batch.
    let h = j["histograms"]["encoder/gate"].as_array().unwrap();
    assert_eq!(h.len(), rows.len());
    for e in h {
        assert_eq!(e[1].as_f64().unwrap(), 16.0 * 256.0, "{e}");
        assert!(e[2].as_f64().unwrap() >= 0.0 && e[3].as_f64().unwrap() <= 1.0, "{e}");
    }
    // The first evaluation is a new best: best.gif, an animation of it.
    let gif = std::fs::read(dir.path().join("tb/best.gif")).unwrap();
    assert!(gif.starts_with(b"GIF89a") && gif.len() > 10_000 && gif.len() < 8 << 20, "{} bytes", gif.len());
    let config = j["texts"]["config"][0].as_str().unwrap();
    assert!(config.contains("[ddpg]") && config.contains("latent = 16"), "{config}");
}
