//! Authentic weights: the learner signs every weights message with ed25519, and
//! every consumer (rollout workers, robots) verifies it against the public key it was
//! given before it decodes a tensor.
//!
//! The signature covers a SHA-256 digest of `"navrl-weights-v1"`, the run, the version
//! and every metadata entry, length-prefixed; the metadata holds the tensors' own
//! SHA-256 checksum, which the policy crate checks on import. A forged message fails
//! the signature; a replayed one carries an old version, which consumers ignore.

use crate::messages::Weights;
pub use ed25519_dalek::{SigningKey, VerifyingKey};
use ed25519_dalek::{Signature, Signer, Verifier};
use sha2::{Digest, Sha256};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AuthError {
    #[error("weights are unsigned (this consumer requires a signature from key {0})")]
    Unsigned(String),
    #[error("weights signature does not verify against key {0}")]
    BadSignature(String),
    #[error("{0}")]
    Key(String),
}

impl AuthError {
    pub fn reason(&self) -> &'static str {
        match self {
            AuthError::Unsigned(_) => "unsigned",
            AuthError::BadSignature(_) => "bad_signature",
            AuthError::Key(_) => "key",
        }
    }
}

fn digest(w: &Weights) -> [u8; 32] {
    let mut h = Sha256::new();
    let mut put = |b: &[u8]| {
        h.update((b.len() as u64).to_le_bytes());
        h.update(b);
    };
    put(b"navrl-weights-v1");
    put(w.run.as_bytes());
    put(&w.version.to_le_bytes());
    for (k, v) in &w.meta {
        put(k.as_bytes());
        put(v.as_bytes());
    }
    h.finalize().into()
}

pub fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    let s = s.trim();
    (s.len() % 2 == 0).then_some(())?;
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok()).collect()
}

/// Signs in place.
pub fn sign(w: &mut Weights, key: &SigningKey) {
    w.signature = key.sign(&digest(w)).to_bytes().to_vec();
}

/// What a consumer accepts.
#[derive(Clone, Debug)]
pub enum Trust {
    /// Only weights signed by this key.
    Key(VerifyingKey),
    /// Anything, signed or not (`--insecure`).
    Anyone,
}

impl Trust {
    pub fn check(&self, w: &Weights) -> Result<(), AuthError> {
        let Trust::Key(k) = self else { return Ok(()) };
        if w.signature.is_empty() {
            return Err(AuthError::Unsigned(hex(k.as_bytes())));
        }
        let sig = Signature::from_slice(&w.signature).map_err(|_| AuthError::BadSignature(hex(k.as_bytes())))?;
        k.verify(&digest(w), &sig).map_err(|_| AuthError::BadSignature(hex(k.as_bytes())))
    }

    /// A public key given as 64 hex characters, or as a file holding them.
    pub fn from_public(s: &str) -> Result<Trust, AuthError> {
        let text = if unhex(s).is_some_and(|b| b.len() == 32) { s.to_string() } else { std::fs::read_to_string(s).map_err(|e| AuthError::Key(format!("weights public key `{s}`: neither 64 hex characters nor a readable file ({e})")))? };
        let bytes: [u8; 32] = unhex(&text).and_then(|b| b.try_into().ok()).ok_or_else(|| AuthError::Key(format!("weights public key `{s}`: expected 64 hex characters")))?;
        VerifyingKey::from_bytes(&bytes).map(Trust::Key).map_err(|e| AuthError::Key(format!("weights public key `{s}`: {e}")))
    }
}

/// The run's signing key at `path`: read, or made (from the OS's randomness) and
/// written with mode 0600, with its public half beside it as `<path>.pub`.
pub fn signing_key(path: &Path) -> Result<SigningKey, AuthError> {
    let err = |e: String| AuthError::Key(format!("weights signing key {}: {e}", path.display()));
    if path.exists() {
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let b: [u8; 32] = unhex(&text).and_then(|b| b.try_into().ok()).ok_or_else(|| err("expected 64 hex characters".into()))?;
        return Ok(SigningKey::from_bytes(&b));
    }
    let mut secret = [0u8; 32];
    rand::fill(&mut secret);
    let key = SigningKey::from_bytes(&secret);
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| err(e.to_string()))?;
    }
    {
        use std::io::Write;
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
        let mut f = o.open(path).map_err(|e| err(e.to_string()))?;
        f.write_all(hex(&secret).as_bytes()).map_err(|e| err(e.to_string()))?;
    }
    std::fs::write(public_path(path), hex(key.verifying_key().as_bytes())).map_err(|e| err(e.to_string()))?;
    Ok(key)
}

/// Where the public half of a signing key file is written.
pub fn public_path(key: &Path) -> std::path::PathBuf {
    let mut p = key.as_os_str().to_owned();
    p.push(".pub");
    p.into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::NamedTensor;
    use crate::F32s;

    fn weights(version: u64) -> Weights {
        Weights { run: "r".into(), version, meta: vec![("navrl.checksum".into(), "abc".into())], tensors: vec![NamedTensor { name: "t".into(), shape: vec![1], data: F32s(vec![1.0]) }], signature: vec![] }
    }

    #[test]
    fn signed_weights_verify_and_forgeries_do_not() {
        let dir = tempfile::tempdir().unwrap();
        let kp = dir.path().join("weights.key");
        let key = signing_key(&kp).unwrap();
        assert_eq!(signing_key(&kp).unwrap().to_bytes(), key.to_bytes(), "read back");
        let trust = Trust::from_public(public_path(&kp).to_str().unwrap()).unwrap();
        let mut w = weights(5);
        assert_eq!(trust.check(&w).unwrap_err().reason(), "unsigned");
        sign(&mut w, &key);
        trust.check(&w).unwrap();
        // Another version, run or checksum with the same signature: refused.
        for f in [|w: &mut Weights| w.version = u64::MAX, |w: &mut Weights| w.run = "other".into(), |w: &mut Weights| w.meta[0].1 = "abd".into()] {
            let mut x = w.clone();
            f(&mut x);
            assert_eq!(trust.check(&x).unwrap_err().reason(), "bad_signature");
        }
        // Signed by someone else.
        let mut y = weights(6);
        sign(&mut y, &SigningKey::from_bytes(&[7; 32]));
        assert_eq!(trust.check(&y).unwrap_err().reason(), "bad_signature");
        assert!(Trust::Anyone.check(&weights(1)).is_ok());
        assert!(Trust::from_public("zz").is_err());
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(std::fs::metadata(&kp).unwrap().permissions().mode() & 0o777, 0o600);
        }
    }
}
