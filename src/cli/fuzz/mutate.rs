//! Mutations, after libFuzzer's: byte and bit edits, the integers and floats that sit on
//! decoders' edges (bincode's varint tags among them), range copies, splices with
//! another corpus entry, and for text a dictionary of the seeds' own words.

use rand::RngExt;
use std::collections::BTreeSet;

/// Longest input tried (a weights seed is below it).
pub const MAX_LEN: usize = 256 << 10;

/// Words taken from the seeds of a text target, plus values that sit on edges.
#[derive(Default)]
pub struct Dict {
    words: Vec<Vec<u8>>,
}

const TEXT_EDGES: &[&str] = &["0", "-1", "1e39", "-1e39", "nan", "NaN", ".nan", "inf", "-inf", ".inf", "1e308", "18446744073709551615", "18446744073709551616", "4294967296", "-0", "1e-45", "9999999999", "true", "[]", "{}", "\"\"", "~", "null", "\n", ": ", ", ", "- ", "[", "]", "=", "#", "'", "\""];

impl Dict {
    pub fn learn(&mut self, seed: &[u8], text: bool) {
        if !text {
            return;
        }
        let mut set: BTreeSet<Vec<u8>> = self.words.drain(..).collect();
        for w in seed.split(|b| !(b.is_ascii_alphanumeric() || *b == b'_' || *b == b'.' || *b == b'-')).filter(|w| !w.is_empty() && w.len() < 40) {
            set.insert(w.to_vec());
        }
        set.extend(TEXT_EDGES.iter().map(|w| w.as_bytes().to_vec()));
        self.words = set.into_iter().collect();
    }
}

fn edge_int(rng: &mut impl RngExt) -> u64 {
    const E: &[u64] = &[0, 1, 2, 0x7f, 0x80, 0xff, 0x100, 0x7fff, 0xffff, 0x7fff_ffff, 0x8000_0000, 0xffff_ffff, 1 << 32, 1 << 40, 1 << 44, i64::MAX as u64, u64::MAX, u64::MAX - 1];
    E[rng.random_range(0..E.len())]
}

fn edge_f32(rng: &mut impl RngExt) -> f32 {
    const E: &[f32] = &[0.0, -0.0, 1.0, -1.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, f32::MIN_POSITIVE, 1e38, -1e9, 1e-40];
    E[rng.random_range(0..E.len())]
}

/// One to four edits of `parent`, sometimes spliced with `other`.
pub fn mutate(parent: &[u8], other: &[u8], dict: &Dict, text: bool, rng: &mut impl RngExt) -> Vec<u8> {
    let mut b = parent.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let n = b.len();
        let at = if n == 0 { 0 } else { rng.random_range(0..n) };
        match rng.random_range(0..12) {
            0 if n > 0 => b[at] ^= 1 << rng.random_range(0..8),
            1 if n > 0 => b[at] = rng.random(),
            2 if n > 0 => {
                // bincode 2's varint tags (u16, u32, u64, u128 follow) and other edges.
                const B: &[u8] = &[0, 1, 0x7f, 0x80, 0xfa, 0xfb, 0xfc, 0xfd, 0xfe, 0xff];
                b[at] = B[rng.random_range(0..B.len())];
            }
            3 if n > 0 => {
                let w = [1usize, 2, 4, 8][rng.random_range(0..4)];
                let v = edge_int(rng).to_le_bytes();
                let end = (at + w).min(n);
                b[at..end].copy_from_slice(&v[..end - at]);
            }
            4 if n >= 4 => {
                let at = rng.random_range(0..=n - 4);
                b[at..at + 4].copy_from_slice(&edge_f32(rng).to_le_bytes());
            }
            5 if n > 0 => {
                let len = rng.random_range(1..=(n - at).min(64));
                b.drain(at..at + len);
            }
            6 => {
                let len = rng.random_range(1..=16);
                let ins: Vec<u8> = (0..len).map(|_| rng.random()).collect();
                b.splice(at..at, ins);
            }
            7 if n > 0 => {
                // Copy a range of itself elsewhere (repeats fields and records).
                let from = rng.random_range(0..n);
                let len = rng.random_range(1..=(n - from).min(256));
                let chunk = b[from..from + len].to_vec();
                b.splice(at..at, chunk);
            }
            8 if !other.is_empty() => {
                // Splice: our head, the other entry's tail.
                let cut = rng.random_range(0..other.len());
                b.truncate(at);
                b.extend_from_slice(&other[cut..]);
            }
            9 if n > 0 => b.truncate(at),
            10 | 11 if text && !dict.words.is_empty() => {
                let w = &dict.words[rng.random_range(0..dict.words.len())];
                if rng.random::<bool>() || n == 0 {
                    b.splice(at..at, w.iter().copied());
                } else {
                    // Replace the word under `at` with a dictionary word.
                    let is_word = |c: u8| c.is_ascii_alphanumeric() || c == b'_' || c == b'.' || c == b'-';
                    let (mut s, mut e) = (at, at);
                    while s > 0 && is_word(b[s - 1]) {
                        s -= 1;
                    }
                    while e < n && is_word(b[e]) {
                        e += 1;
                    }
                    b.splice(s..e, w.iter().copied());
                }
            }
            _ => {}
        }
    }
    b.truncate(MAX_LEN);
    b
}
