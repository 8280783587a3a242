//! `navrl chaos fuzz`: mutational fuzzing of every decoder, on the stable toolchain.
//!
//! Coverage-guided fuzzers (libFuzzer through cargo fuzz, AFL++) need nightly's
//! sanitizer flags or a second instrumented build of every dependency, zenoh
//! included; a fresh machine may have neither the toolchain nor the time. This runs
//! in the release binary. Its feedback is the decoder's outcome instead of edge
//! coverage: an input whose outcome is new (accepted, or refused for a reason not seen
//! before, numbers folded) joins the corpus, so mutations climb through the checks one
//! refusal at a time. Blind spots against true coverage: two inputs refused with the
//! same words count as one, however different the paths they took.
//!
//! A panic in any thread, and an input slower than `--slow-ms`, is a finding: the
//! input goes to `target/fuzz-findings/` and the command exits 1. New inputs go to
//! the corpus directory (`tests/fuzz-corpus/<target>/`, kept in the repository) with
//! `--save`.

mod mutate;
mod targets;

use anyhow::Context;
use clap::Args;
use rand::{RngExt, SeedableRng};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct FuzzArgs {
    /// Targets to fuzz (default: all); `--list` names them.
    #[arg(long = "target")]
    targets: Vec<String>,
    /// Seconds per target.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Corpus directory, one subdirectory per target.
    #[arg(long, default_value = "tests/fuzz-corpus")]
    corpus: PathBuf,
    /// Write new corpus entries to the corpus directory.
    #[arg(long)]
    save: bool,
    /// Where findings (panicking or slow inputs) are written.
    #[arg(long, default_value = "target/fuzz-findings")]
    findings: PathBuf,
    /// An input taking longer than this (ms) is a finding.
    #[arg(long, default_value_t = 2000)]
    slow_ms: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Names the targets and exits.
    #[arg(long)]
    list: bool,
    /// One JSON line only.
    #[arg(long)]
    json: bool,
}

/// What a decoder did with an input: `Ok(what)` or `Err(why)`.
pub type Outcome = Result<String, String>;

/// Panics seen in any thread while an input runs (the hook records, never exits).
static PANICS: Mutex<Vec<String>> = Mutex::new(Vec::new());

/// An outcome folded to its reason: the first line, numbers as `#`, what is quoted or
/// bracketed (input echoed back) dropped, and nothing after an unprintable character.
/// So "32 bytes" and "33 bytes", or "unknown field `ab`" and "unknown field `cd`", are
/// one outcome.
fn signature(o: &Outcome) -> String {
    let (tag, text) = match o {
        Ok(t) => ("ok", t),
        Err(t) => ("err", t),
    };
    let mut s = String::with_capacity(SIGNATURE_LEN + 4);
    s.push_str(tag);
    s.push(':');
    let mut digit = false;
    let mut close: Option<char> = None;
    let mut escaped = false;
    for c in text.lines().next().unwrap_or("").replace("``", "`").chars() {
        // Unprintable text is input echoed back: the reason came before it.
        if s.len() >= SIGNATURE_LEN || !(c.is_ascii_graphic() || c == ' ') {
            break;
        }
        if let Some(q) = close {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == q {
                close = None;
                s.push(c);
            }
            continue;
        }
        close = match c {
            '`' | '"' | '\'' => Some(c),
            '[' => Some(']'),
            '(' => Some(')'),
            '{' => Some('}'),
            _ => None,
        };
        if c.is_ascii_digit() {
            if !digit {
                s.push('#');
            }
            digit = true;
        } else {
            digit = false;
            s.push(c);
        }
    }
    s
}

/// Characters of an outcome that tell outcomes apart: the reason, not the detail.
const SIGNATURE_LEN: usize = 72;
/// A bigger corpus only dilutes the mutations; outcomes past it are still counted.
const CORPUS_CAP: usize = 2048;
/// Entries written per target per `--save`, to keep the repository's corpus small.
const SAVE_CAP: usize = 64;

fn hash(b: &[u8]) -> String {
    use sha2::Digest;
    let d = sha2::Sha256::digest(b);
    d[..8].iter().map(|x| format!("{x:02x}")).collect()
}

#[derive(Default, serde::Serialize)]
struct Report {
    target: &'static str,
    execs: u64,
    execs_per_s: f64,
    /// Distinct outcomes seen.
    outcomes: usize,
    corpus: usize,
    /// Entries found this run (written with --save).
    new: usize,
    panics: u64,
    slow: u64,
    slowest_ms: f64,
    findings: Vec<String>,
}

fn load_dir(dir: &Path) -> Vec<Vec<u8>> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir).into_iter().flatten().flatten().map(|e| e.path()).filter(|p| p.is_file()).collect();
    names.sort();
    names.iter().filter_map(|p| navrl_sim::error::read_bounded(p, mutate::MAX_LEN as u64).ok()).collect()
}

fn fuzz_one(t: &targets::Target, a: &FuzzArgs, rng: &mut rand_pcg::Pcg64Mcg, bar: &indicatif::ProgressBar) -> anyhow::Result<Report> {
    let mut ctx = targets::Ctx::new()?;
    let dir = a.corpus.join(t.name);
    let mut corpus: Vec<Vec<u8>> = vec![];
    let mut seen: HashSet<String> = HashSet::new();
    let mut r = Report { target: t.name, ..Default::default() };
    let mut dict = mutate::Dict::default();
    let inputs: Vec<Vec<u8>> = (t.seeds)().into_iter().chain(load_dir(&dir)).collect();
    for s in &inputs {
        dict.learn(s, t.text);
    }
    let run = |ctx: &mut targets::Ctx, input: &[u8], r: &mut Report| -> Option<Outcome> {
        PANICS.lock().unwrap().clear();
        let t0 = Instant::now();
        // The decoders' own refusal lines would be millions; findings are logged below.
        let quiet = tracing::subscriber::NoSubscriber::default();
        let out = tracing::subscriber::with_default(quiet, || std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (t.run)(ctx, input))));
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        r.execs += 1;
        r.slowest_ms = r.slowest_ms.max(ms);
        let panics = std::mem::take(&mut *PANICS.lock().unwrap());
        let finding = |kind: &str, what: String, r: &mut Report| {
            let path = a.findings.join(format!("{}-{kind}-{}", t.name, hash(input)));
            let _ = std::fs::create_dir_all(&a.findings).and_then(|_| std::fs::write(&path, input));
            tracing::error!("fuzz {}: {kind} on {} ({} bytes): {what}", t.name, path.display(), input.len());
            r.findings.push(format!("{kind}: {what} ({})", path.display()));
        };
        if !panics.is_empty() || out.is_err() {
            r.panics += 1;
            finding("panic", panics.join("; "), r);
            return None;
        }
        if ms > a.slow_ms as f64 {
            r.slow += 1;
            finding("slow", format!("{ms:.0} ms"), r);
        }
        out.ok()
    };
    for s in inputs {
        if let Some(o) = run(&mut ctx, &s, &mut r) {
            if seen.insert(signature(&o)) {
                corpus.push(s);
            }
        }
    }
    let known: HashSet<String> = corpus.iter().map(|c| hash(c)).collect();
    anyhow::ensure!(!corpus.is_empty(), "fuzz {}: no seed input ran", t.name);
    let t0 = Instant::now();
    let budget = Duration::from_secs_f64(a.seconds.max(0.0));
    let mut fresh = vec![];
    while t0.elapsed() < budget {
        let parent = &corpus[rng.random_range(0..corpus.len())];
        let other = &corpus[rng.random_range(0..corpus.len())];
        let input = mutate::mutate(parent, other, &dict, t.text, rng);
        if let Some(o) = run(&mut ctx, &input, &mut r) {
            if seen.insert(signature(&o)) && corpus.len() < CORPUS_CAP {
                fresh.push(corpus.len());
                corpus.push(input);
            }
        }
        if r.execs % 256 == 0 {
            bar.set_message(format!("{}: {} execs, {} outcomes, {} panics", t.name, r.execs, seen.len(), r.panics));
        }
    }
    r.execs_per_s = r.execs as f64 / t0.elapsed().as_secs_f64().max(1e-9);
    r.outcomes = seen.len();
    r.corpus = corpus.len();
    r.new = fresh.iter().filter(|i| !known.contains(&hash(&corpus[**i]))).count();
    if a.save {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for i in fresh.iter().take(SAVE_CAP) {
            std::fs::write(dir.join(hash(&corpus[*i])), &corpus[*i]).with_context(|| format!("writing to {}", dir.display()))?;
        }
    }
    Ok(r)
}

pub fn run(a: FuzzArgs) -> anyhow::Result<()> {
    let all = targets::all();
    if a.list {
        for t in &all {
            println!("{:<12} {}", t.name, t.about);
        }
        return Ok(());
    }
    let chosen: Vec<&targets::Target> = if a.targets.is_empty() {
        all.iter().collect()
    } else {
        a.targets.iter().map(|n| all.iter().find(|t| t.name == n).ok_or_else(|| anyhow::anyhow!("no fuzz target `{n}` (`navrl chaos fuzz --list` names them)"))).collect::<anyhow::Result<_>>()?
    };
    // Record panics instead of ending the process (see `panics_are_failures`).
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let at = info.location().map(|l| format!("{}:{}", l.file(), l.line())).unwrap_or_default();
        let what = info.payload().downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| info.payload().downcast_ref::<String>().cloned()).unwrap_or_default();
        PANICS.lock().unwrap().push(format!("panicked at {at}: {what}"));
    }));
    let bar = super::progress::bar(a.json, 0.0);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(a.seed);
    let mut reports = vec![];
    let result = (|| -> anyhow::Result<()> {
        for t in &chosen {
            let r = fuzz_one(t, &a, &mut rng, &bar)?;
            if !a.json {
                bar.println(format!("{:<12} {:>8} execs {:>8.0}/s {:>4} outcomes {:>4} corpus {:>3} new  panics {}  slow {}  slowest {:.1} ms", r.target, r.execs, r.execs_per_s, r.outcomes, r.corpus, r.new, r.panics, r.slow, r.slowest_ms));
            }
            reports.push(r);
        }
        Ok(())
    })();
    std::panic::set_hook(previous);
    bar.finish_and_clear();
    result?;
    let panics: u64 = reports.iter().map(|r| r.panics).sum();
    let slow: u64 = reports.iter().map(|r| r.slow).sum();
    let by_target: BTreeMap<&str, &Report> = reports.iter().map(|r| (r.target, r)).collect();
    println!("{}", serde_json::json!({"fuzz": by_target, "execs": reports.iter().map(|r| r.execs).sum::<u64>(), "panics": panics, "slow": slow}));
    anyhow::ensure!(panics == 0 && slow == 0, "fuzzing found {panics} panicking and {slow} slow inputs (in {})", a.findings.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signatures_fold_numbers_quotes_and_echoed_bytes() {
        let s = |t: &str| signature(&Err(t.to_string()));
        assert_eq!(s("payload of 32 bytes"), s("payload of 33 bytes"));
        assert_eq!(s("unknown field `ab`, expected one of `x`"), s("unknown field `cd`, expected one of `y`"));
        assert_eq!(s("bad magic [fe, 01]"), s("bad magic [00, aa]"));
        assert_eq!(s("not PGM (magic `\u{1}\u{2}`)"), s("not PGM (magic `\u{3}`)"));
        assert_ne!(s("too short"), s("too long"));
        assert_ne!(signature(&Ok("x".into())), signature(&Err("x".into())));
    }

    fn explode(_: &mut targets::Ctx, b: &[u8]) -> Outcome {
        match b.first() {
            Some(0xAB) => panic!("hostile byte"),
            Some(_) => Ok("fine".into()),
            None => Err("empty".into()),
        }
    }

    #[test]
    fn a_panicking_input_is_a_finding_written_to_disk() {
        let dir = tempfile::tempdir().unwrap();
        let t = targets::Target { name: "explode", about: "", text: false, seeds: || vec![vec![1, 2, 3]], run: explode };
        let a = FuzzArgs { targets: vec![], seconds: 0.5, corpus: dir.path().join("corpus"), save: false, findings: dir.path().join("findings"), slow_ms: 2000, seed: 7, list: false, json: true };
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let r = fuzz_one(&t, &a, &mut rng, &indicatif::ProgressBar::hidden()).unwrap();
        assert!(r.panics > 0, "byte mutations never produced 0xAB in {} execs", r.execs);
        let found: Vec<Vec<u8>> = std::fs::read_dir(dir.path().join("findings")).unwrap().map(|e| std::fs::read(e.unwrap().path()).unwrap()).collect();
        assert!(!found.is_empty() && found.iter().all(|f| f[0] == 0xAB), "findings hold the inputs that panicked");
    }
}
