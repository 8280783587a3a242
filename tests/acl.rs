//! The secure cluster's router, for real: `navrl replay-server` started with the
//! shipped deploy/zenoh/acl.json5 (TLS, user/password, access control), with
//! certificates this test makes (rcgen) and a credentials file of its own. `navrl
//! chaos acl` then tries, with each role's credentials, what the ACL must refuse:
//! no credentials or a wrong password (no session), a worker putting weights, replay
//! stats or sample replies, reading another worker's transitions or writing under its
//! id; and what it must let through: a worker's own transitions and stats, weights
//! reaching workers, the learner's sample requests. Then a real learner and worker
//! train through it, each with its own credentials: everything the worker produced is
//! acknowledged, it drives on the learner's signed weights, and the learner counts its
//! episodes from its stats; `navrl status` with the read-only monitor user sees them.

mod util;

use std::path::Path;
use std::time::Duration;
use util::{free_port, navrl, Proc};

/// A CA and a router certificate for 127.0.0.1, in `dir/certs/`.
fn certs(dir: &Path) {
    use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair, SanType};
    let certs = dir.join("certs");
    std::fs::create_dir_all(&certs).unwrap();
    let mut ca = CertificateParams::new(vec![]).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca = CertifiedIssuer::self_signed(ca, KeyPair::generate().unwrap()).unwrap();
    let mut router = CertificateParams::new(vec!["localhost".to_string()]).unwrap();
    router.subject_alt_names.push(SanType::IpAddress("127.0.0.1".parse().unwrap()));
    let key = KeyPair::generate().unwrap();
    let cert = router.signed_by(&key, &ca).unwrap();
    std::fs::write(certs.join("ca.pem"), ca.pem()).unwrap();
    std::fs::write(certs.join("router.pem"), cert.pem()).unwrap();
    std::fs::write(certs.join("router-key.pem"), key.serialize_pem()).unwrap();
}

#[test]
fn the_secure_router_refuses_what_each_role_must_not_do() {
    let dir = tempfile::tempdir().unwrap();
    certs(dir.path());
    std::fs::write(dir.path().join("credentials.txt"), "w1:pw1-test\nw2:pw2-test\nlearner:pl-test\nmonitor:pm-test\n").unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let mut router = navrl();
    router.current_dir(dir.path()).args(["replay-server", "--run", "acl", "--listen", &ep]).arg("--zenoh-config").arg(root.join("deploy/zenoh/acl.json5")).arg("--data-dir").arg(dir.path().join("replay"));
    let mut router = Proc::start(router);
    std::thread::sleep(Duration::from_millis(800));
    let out = navrl()
        .current_dir(dir.path())
        .args(["chaos", "acl", "--run", "acl", "--connect", &ep, "--worker", "w1:pw1-test", "--other", "w2:pw2-test", "--learner", "learner:pl-test"])
        .arg("--zenoh-config")
        .arg(root.join("deploy/zenoh/client.json5"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap_or("{}")).unwrap_or_default();
    assert!(out.status.success() && last["passed"] == true, "{text}");
    assert_eq!(last["checks"].as_array().unwrap().len(), 14, "{last}");
    // The roles themselves, through the same router, each with its own credentials.
    let cfg = util::write_config(dir.path(), "");
    let client = root.join("deploy/zenoh/client.json5");
    let role = |user: &str, pw: &str, args: &[&str]| {
        let mut c = navrl();
        c.current_dir(dir.path()).env("NAVRL_ZENOH_USER", user).env("NAVRL_ZENOH_PASSWORD", pw).args(args).args(["--connect", &ep, "--run", "acl"]).arg("--zenoh-config").arg(&client).arg("--config").arg(&cfg);
        c
    };
    let mut learner = role("learner", "pl-test", &["learner", "--id", "learner-0"]);
    learner.arg("--run-dir").arg(dir.path().join("learner")).arg("--weights-key").arg(dir.path().join("weights.key"));
    let mut learner = Proc::start(learner);
    let public = dir.path().join("weights.key.pub");
    let t = std::time::Instant::now();
    while !public.exists() {
        assert!(t.elapsed() < Duration::from_secs(30), "no public key");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut worker = role("w1", "pw1-test", &["worker", "--id", "w1", "--max-env-steps", "20000"]);
    worker.arg("--weights-public-key").arg(&public);
    let mut worker = Proc::start(worker);
    assert!(worker.finish(Duration::from_secs(120)).success(), "the worker failed");
    let w = worker.json("role", "worker");
    assert_eq!(w["acknowledged"], w["produced"], "everything the worker produced was stored: {w}");
    assert!(w["policy_version"].as_u64().unwrap() > 0, "the worker drove on the learner's signed weights: {w}");
    // `navrl status` with the read-only monitor user sees the roles and their figures.
    let out = navrl()
        .current_dir(dir.path())
        .env("NAVRL_ZENOH_USER", "monitor")
        .env("NAVRL_ZENOH_PASSWORD", "pm-test")
        .args(["status", "--json", "--seconds", "3", "--run", "acl", "--connect", &ep])
        .arg("--zenoh-config")
        .arg(&client)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let st: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap_or("")).unwrap();
    let alive = |role: &str| st["roles"].as_array().unwrap().iter().any(|r| r["role"] == role && r["alive"] == true);
    assert!(alive("replay") && alive("learner"), "{st}");
    assert!(st["learner"][0]["updates"].as_u64().is_some_and(|u| u > 0) && st["replay"][0]["inserted"].as_u64().is_some_and(|n| n > 0), "{st}");
    // The learner works through what was stored before it is stopped.
    std::thread::sleep(Duration::from_secs(1));
    learner.signal(libc::SIGTERM);
    assert!(learner.finish(Duration::from_secs(30)).success());
    let l = learner.json("role", "learner");
    assert!(l["updates"].as_u64().unwrap() > 0, "{l}");
    // The worker's stats reached the learner through the ACL: it counted the episodes
    // itself (its stats go out every 500 ms, so the last few may be missing).
    let (heard, finished) = (l["episodes"].as_u64().unwrap(), w["episodes"].as_u64().unwrap());
    assert!(heard > 0 && heard <= finished && l["worker_stats_refused"] == 0, "the learner counted {heard} of the worker's {finished} episodes: {l}");
    router.signal(libc::SIGTERM);
    assert!(router.finish(Duration::from_secs(20)).success());
}
