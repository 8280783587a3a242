//! `navrl chaos fuzz` over every decoder, seeded from the repository's corpus
//! (tests/fuzz-corpus): no input may panic any thread or take longer than --slow-ms.

mod util;

#[test]
fn no_decoder_panics_or_stalls_on_mutated_input() {
    let out = util::navrl().current_dir(env!("CARGO_MANIFEST_DIR")).args(["chaos", "fuzz", "--seconds", "4", "--slow-ms", "2000", "--json"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let j: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or("")).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {stdout}{stderr}"));
    assert_eq!(j["panics"], 0, "panicking inputs (in target/fuzz-findings): {j}\n{stderr}");
    assert_eq!(j["slow"], 0, "slow inputs (in target/fuzz-findings): {j}\n{stderr}");
    assert!(out.status.success(), "{stderr}");
    let targets = j["fuzz"].as_object().unwrap();
    assert_eq!(targets.len(), 10, "{j}");
    for (name, t) in targets {
        assert!(t["execs"].as_u64().unwrap() > 1000, "{name} ran only {} inputs", t["execs"]);
        assert!(t["outcomes"].as_u64().unwrap() >= 3, "{name}'s mutations reached only {} outcomes", t["outcomes"]);
    }
}
