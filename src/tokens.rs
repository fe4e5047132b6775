//! API tokens: what one is, what it may do, and how it is kept. A token is `ubo_` followed by
//! 256 random bits (43 characters of URL-safe base64): the prefix lets secret scanners find a
//! leaked one. It is shown once, when made; the database keeps only its SHA-256 (a slow hash
//! adds nothing for a random 256-bit secret). Pure: no I/O.

use base64::Engine as _;
use rand::RngExt;
use sha2::{Digest, Sha256};

/// What a token may do. Each scope includes the ones before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Scope {
    /// Every GET, and predict: look at studies, trials, incumbents and the model.
    Read,
    /// Also ask, tell, heartbeat and import: run a study.
    Write,
    /// Also create and delete studies, and manage tokens.
    Admin,
}

impl Scope {
    pub const ALL: [Scope; 3] = [Scope::Read, Scope::Write, Scope::Admin];

    /// The scope's name in storage, on the command line and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Scope::Read => "read",
            Scope::Write => "write",
            Scope::Admin => "admin",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|scope| scope.as_str() == s)
    }
}

/// The prefix every token starts with.
pub const PREFIX: &str = "ubo_";

/// Random bytes in a token.
const SECRET_BYTES: usize = 32;

/// A new token: the secret to show once, and the hash to store.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NewToken {
    pub secret: String,
    pub hash: String,
}

/// Makes a token from 256 bits of the operating system's randomness.
pub fn generate() -> NewToken {
    let mut bytes = [0u8; SECRET_BYTES];
    rand::rng().fill(&mut bytes[..]);
    let secret = format!(
        "{PREFIX}{}",
        base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes)
    );
    NewToken {
        hash: hash(&secret),
        secret,
    }
}

/// Whether `secret` looks like a token this server makes (prefix, length, alphabet).
pub fn well_formed(secret: &str) -> bool {
    secret.strip_prefix(PREFIX).is_some_and(|rest| {
        rest.len() == 43
            && rest
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    })
}

/// The stored form of a token: its SHA-256, in hex.
pub fn hash(secret: &str) -> String {
    Sha256::digest(secret.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_prefixed_random_and_stored_as_hashes() {
        let a = generate();
        let b = generate();
        assert_ne!(a.secret, b.secret);
        assert!(well_formed(&a.secret), "{}", a.secret);
        assert_eq!(a.hash, hash(&a.secret));
        assert_eq!(a.hash.len(), 64);
        assert!(!a.hash.contains(&a.secret[4..]));
        assert!(!well_formed("ubo_short") && !well_formed(&a.secret[1..]));
        // FIPS 180-2's test vector.
        assert_eq!(
            hash("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert!(Scope::Admin > Scope::Write && Scope::Write > Scope::Read);
        assert_eq!(Scope::parse("write"), Some(Scope::Write));
    }
}
