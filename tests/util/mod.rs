//! Helpers for tests that start the real `navrl` binary.
#![allow(dead_code)]

pub mod stall;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub fn navrl() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_navrl"));
    c.env("NAVRL_LOG", "info,zenoh=warn,zenoh_transport=warn,cdr_encoding=error");
    c
}

/// A small, fast configuration for integration tests.
pub const TEST_CONFIG: &str = r#"
[run]
seed = 3
[arch]
hidden = 64
latent = 16
[rollout]
envs = 4
warmup_steps = 200
[rollout.pool]
initial = 2
capacity = 4
grow_every = 1000
[replay.limiter]
samples_per_insert = 8.0
min_size = 500
error_buffer = 20000.0
[replay]
snapshot_interval_s = 5
[learner]
eval_every_env_steps = 0
publish_every = 10
checkpoint_every = 1000000
[worker]
publish_every = 64
resend_after_ms = 1500
"#;

/// Writes TEST_CONFIG with `extra` merged over it, table by table (TOML refuses a
/// table declared twice, so the two texts cannot simply be concatenated).
pub fn write_config(dir: &Path, extra: &str) -> PathBuf {
    fn merge(base: &mut toml::Table, over: toml::Table) {
        for (k, v) in over {
            match (base.get_mut(&k), v) {
                (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
                (_, v) => {
                    base.insert(k, v);
                }
            }
        }
    }
    let mut base: toml::Table = TEST_CONFIG.parse().unwrap();
    merge(&mut base, extra.parse().expect("the test's extra configuration"));
    let p = dir.join("test.toml");
    std::fs::write(&p, toml::to_string(&base).unwrap()).unwrap();
    p
}

/// The server half of the two-process cluster: `navrl train --roles replay,learner`
/// listening on a loopback endpoint of its own, as run `name` under `dir`. Returns it
/// with the endpoint and the learner's public key (waited for: workers need it).
pub fn replay_and_learner(dir: &Path, cfg: &Path, name: &str) -> (Proc, String, PathBuf) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut server = navrl();
    server.args(["train", "--quiet", "--minutes", "0", "--final-eval-scenarios", "0", "--roles", "replay,learner", "--name", name]);
    server.arg("--config").arg(cfg).arg("--runs-dir").arg(dir).arg("--listen").arg(&endpoint);
    let server = Proc::start(server);
    // The learner's public key, written beside its signing key when it starts.
    let public = dir.join(name).join("weights.key.pub");
    let t = Instant::now();
    while !public.exists() {
        assert!(t.elapsed() < Duration::from_secs(30), "the learner wrote no public key");
        std::thread::sleep(Duration::from_millis(50));
    }
    (server, endpoint, public)
}

/// A Zenoh router the test holds, on a loopback port of its own, multicast off;
/// `lease_ms` shortens the transport lease (how fast a dead peer is noticed).
pub fn router(lease_ms: Option<u64>) -> (zenoh::Session, String) {
    use zenoh::Wait;
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"router\"").unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"{ep}\"]")).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    if let Some(ms) = lease_ms {
        c.insert_json5("transport/link/tx/lease", &ms.to_string()).unwrap();
    }
    (zenoh::open(c).wait().unwrap(), ep)
}

/// A pipe of the smallest capacity (one page), for a child's stderr that nobody reads
/// until the test says so: the terminal or journal that stops taking output.
pub fn stalled_pipe() -> (std::io::PipeReader, Stdio, usize) {
    use std::os::fd::AsRawFd;
    let (r, w) = std::io::pipe().unwrap();
    // SAFETY: resizes a pipe this function owns; F_GETPIPE_SZ reads what it became.
    let cap = unsafe {
        libc::fcntl(w.as_raw_fd(), libc::F_SETPIPE_SZ, 4096);
        libc::fcntl(w.as_raw_fd(), libc::F_GETPIPE_SZ)
    };
    (r, Stdio::from(w), cap.max(0) as usize)
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A running process whose stdout lines arrive on a channel (stderr is inherited).
pub struct Proc {
    pub child: Child,
    pub lines: mpsc::Receiver<String>,
    pub seen: Vec<String>,
}

impl Proc {
    pub fn start(cmd: Command) -> Proc {
        Proc::start_with_stderr(cmd, Stdio::inherit())
    }

    pub fn start_with_stderr(mut cmd: Command, stderr: Stdio) -> Proc {
        let mut child = cmd.stdout(Stdio::piped()).stderr(stderr).spawn().expect("starting navrl");
        let out = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        Proc { child, lines: rx, seen: vec![] }
    }

    /// Waits for a stdout line containing every needle.
    pub fn wait_for(&mut self, needles: &[&str], timeout: Duration) -> String {
        self.wait_for_nth(needles, 1, timeout)
    }

    /// Waits until `n` stdout lines so far contain every needle; returns the n-th.
    pub fn wait_for_nth(&mut self, needles: &[&str], n: usize, timeout: Duration) -> String {
        let t0 = Instant::now();
        let hit = |l: &String| needles.iter().all(|x| l.contains(x));
        loop {
            if let Some(l) = self.seen.iter().filter(|l| hit(l)).nth(n - 1) {
                return l.clone();
            }
            if t0.elapsed() >= timeout {
                panic!("fewer than {n} lines with {needles:?} within {timeout:?}; seen: {:#?}", self.seen);
            }
            if let Ok(l) = self.lines.recv_timeout(Duration::from_millis(100)) {
                self.seen.push(l);
            }
        }
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: sends a signal to our own child process.
        unsafe {
            libc::kill(self.child.id() as i32, sig);
        }
    }

    /// Waits for exit (killing after the timeout) and collects the remaining lines.
    pub fn finish(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    self.seen.push(l);
                }
                return st;
            }
            if t0.elapsed() > timeout {
                let _ = self.child.kill();
                panic!("process did not exit within {timeout:?}; seen: {:#?}", self.seen);
            }
            while let Ok(l) = self.lines.try_recv() {
                self.seen.push(l);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The last stdout line that parses as JSON with `key` equal to `value`.
    pub fn json(&self, key: &str, value: &str) -> serde_json::Value {
        self.seen
            .iter()
            .rev()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .find(|v| v.get(key).and_then(|x| x.as_str()) == Some(value))
            .unwrap_or_else(|| panic!("no JSON line with {key} = {value}; seen: {:#?}", self.seen))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The eclipse-zenoh release the Python peers pin: navrl's zenoh version.
pub const PY_ZENOH: &str = "1.10.2";

/// A Python that passes `probe`: the system's when it does, else a virtualenv under
/// target/`venv` with `packages` installed (made once per test binary at a time).
pub fn python(venv: &str, probe: &str, packages: &[&str]) -> PathBuf {
    static MAKING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = MAKING.lock().unwrap_or_else(|e| e.into_inner());
    let has = |py: &Path| Command::new(py).args(["-c", probe]).output().is_ok_and(|o| o.status.success());
    let system = PathBuf::from("python3");
    if has(&system) {
        return system;
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target").join(venv);
    let py = venv.join("bin/python");
    if !has(&py) {
        let st = Command::new("python3").arg("-m").arg("venv").arg(&venv).status().expect("python3 is needed for the tests against Python implementations");
        assert!(st.success(), "python3 -m venv {} failed", venv.display());
        let st = Command::new(&py).args(["-m", "pip", "install", "--quiet"]).args(packages).status().expect("pip");
        assert!(st.success(), "pip install {packages:?} failed");
        assert!(has(&py), "{} still fails `{probe}` after installing {packages:?}", py.display());
    }
    py
}

/// A Python with rosbags and eclipse-zenoh (pinned to navrl's zenoh).
pub fn ros_python() -> PathBuf {
    let probe = format!("import rosbags, zenoh, importlib.metadata as m; assert m.version('eclipse-zenoh') == '{PY_ZENOH}'");
    python("py-ros-venv", &probe, &["rosbags", &format!("eclipse-zenoh=={PY_ZENOH}")])
}

/// A Python with the tensorboard package (its event-file reader).
pub fn tb_python() -> PathBuf {
    python("py-tb-venv", "import tensorboard.backend.event_processing.event_accumulator", &["tensorboard"])
}
