//! Who may act in a run: a secret the supervisor draws for each run and
//! hands to the processes it starts (on their stdin, never on argv, which
//! `ps` shows anyone). Each robot gets only its own slot's token, a keyed
//! hash of the secret. The token itself never goes into shared memory
//! (where another process of the same user could read it): each message a
//! robot publishes carries its [`proof`], a keyed hash of its publisher's
//! id under the token, which is worth nothing from any other publisher.
//! Physics, which holds the secret, binds a slot to the publisher whose
//! READY carried a good proof, refuses another READY while that process
//! lives, and takes the slot's commands from that publisher alone.

use crate::sys::RandomError;

/// A run's secret that is not 32 hex digits ([`Secret::from_hex`]).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("the run's secret must be 32 hex digits")]
pub struct SecretHexError;

/// The activation line could not be read ([`Activation::read`]).
#[derive(Debug, thiserror::Error)]
pub enum ActivationError {
    #[error("stdin: {0}")]
    Read(#[source] std::io::Error),
    #[error("stdin: expected `SLOT HEADING_BITS SEED TOKEN`, got {0:?}")]
    Malformed(String),
}

/// A run's secret: 128 bits from the kernel's random source.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Secret([u8; 16]);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("Secret(..)")
    }
}

impl Secret {
    pub fn fresh() -> Result<Secret, RandomError> {
        crate::sys::random_bytes().map(Secret)
    }

    /// The token of robot `slot`: SipHash-2-4 of the slot keyed with the
    /// secret (a robot knowing its own token learns nothing of another's).
    pub fn token(&self, slot: usize) -> u64 {
        use std::hash::Hasher;
        let mut h = siphasher::sip::SipHasher24::new_with_key(&self.0);
        h.write(&(slot as u64).to_le_bytes());
        h.finish()
    }

    /// A key of its own for one use, named by `context` (SipHash-2-4 with a
    /// 128-bit output of `context`, keyed with this secret): whoever holds
    /// this secret derives it, and it reveals nothing of this secret.
    pub fn derive(&self, context: &[u8]) -> Secret {
        use siphasher::sip128::Hasher128;
        use std::hash::Hasher;
        let mut h = siphasher::sip128::SipHasher24::new_with_key(&self.0);
        h.write(context);
        Secret(h.finish128().as_u128().to_le_bytes())
    }

    /// The key itself (to key another MAC with it, as a host key is).
    pub fn bytes(&self) -> [u8; 16] {
        self.0
    }

    /// 32 hex digits, as handed over.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    pub fn from_hex(s: &str) -> Result<Secret, SecretHexError> {
        let s = s.trim();
        if s.len() != 32 || !s.is_ascii() {
            return Err(SecretHexError);
        }
        let mut out = [0u8; 16];
        for (i, b) in out.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|_| SecretHexError)?;
        }
        Ok(Secret(out))
    }
}

/// What a robot of `slot` holding `token` puts in every message it sends
/// from the publisher whose id (`UniquePublisherId::value`) is `publisher`:
/// SipHash-2-4 of the id (16 bytes, little-endian) keyed with the token and
/// the slot (8 bytes each, little-endian). Whoever reads it learns nothing
/// of the token and cannot use it from another publisher. The Python robot
/// package computes the same (`swarm_robot.proof`, whose
/// `python3 -m swarm_robot.proof` prints the vector the test below checks).
pub fn proof(token: u64, slot: usize, publisher: u128) -> u64 {
    use std::hash::Hasher;
    let mut key = [0u8; 16];
    key[..8].copy_from_slice(&token.to_le_bytes());
    key[8..].copy_from_slice(&(slot as u64).to_le_bytes());
    let mut h = siphasher::sip::SipHasher24::new_with_key(&key);
    h.write(&publisher.to_le_bytes());
    h.finish()
}

/// Robot `slot`'s own seed in a run of seed `run_seed`: SipHash-2-4 of the
/// slot under a key made of the run's seed. Runs of the same seed give a slot
/// the same seed (the robots' randomness replays); robots are told only their
/// own, and from its own seed and slot a robot cannot compute another's
/// without the run's seed, which no robot is told. (The run's seed is in the
/// config: it is no secret from whoever wrote that.) The Python package reads
/// it from the activation (`spec["seed"]`); the shipped Rust laws use none.
pub fn robot_seed(run_seed: u64, slot: usize) -> u64 {
    use std::hash::Hasher;
    let mut key = [0u8; 16];
    key[..8].copy_from_slice(&run_seed.to_le_bytes());
    key[8..].copy_from_slice(b"robotsd1");
    let mut h = siphasher::sip::SipHasher24::new_with_key(&key);
    h.write(&(slot as u64).to_le_bytes());
    h.finish()
}

/// What the supervisor hands a robot process on stdin: one line,
/// `SLOT HEADING_BITS SEED TOKEN` (the heading's f64 bits, the robot's seed
/// ([`robot_seed`]) and the token in hex).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Activation {
    pub slot: usize,
    /// The brain's initial heading interpretation.
    pub heading: f64,
    /// The robot's own seed, for a law that draws random numbers.
    pub seed: u64,
    pub token: u64,
}

impl Activation {
    pub fn line(&self) -> String {
        format!("{} {:x} {:x} {:x}\n", self.slot, self.heading.to_bits(), self.seed, self.token)
    }

    /// Reads the line; `None` when the supervisor hung up first (a standby
    /// process that was never needed).
    pub fn read(mut input: impl std::io::BufRead) -> Result<Option<Activation>, ActivationError> {
        let mut line = String::new();
        if input.read_line(&mut line).map_err(ActivationError::Read)? == 0 {
            return Ok(None);
        }
        let bad = || ActivationError::Malformed(line.trim().to_string());
        let mut it = line.split_whitespace();
        let slot = it.next().and_then(|s| s.parse().ok()).ok_or_else(bad)?;
        let mut hex = || it.next().and_then(|h| u64::from_str_radix(h, 16).ok()).ok_or_else(bad);
        let heading = f64::from_bits(hex()?);
        let seed = hex()?;
        let token = hex()?;
        Ok(Some(Activation { slot, heading, seed, token }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_differ_per_slot_and_per_run() {
        let (a, b) = (Secret::fresh().unwrap(), Secret::fresh().unwrap());
        assert_ne!(a, b);
        assert_ne!(a.token(0), a.token(1));
        assert_ne!(a.token(3), b.token(3));
        assert_eq!(Secret::from_hex(&a.to_hex()).unwrap(), a);
        assert_eq!(format!("{a:?}"), "Secret(..)", "never printed");
        assert!(Secret::from_hex("abc").is_err() && Secret::from_hex(&"g".repeat(32)).is_err());
    }

    #[test]
    fn a_derived_key_is_the_same_for_every_holder_and_differs_by_context() {
        let a = Secret::from_hex("00112233445566778899aabbccddeeff").unwrap();
        assert_eq!(a.derive(b"frames r1"), a.derive(b"frames r1"));
        assert_ne!(a.derive(b"frames r1"), a.derive(b"frames r2"));
        assert_ne!(a.derive(b"frames r1"), a);
        assert_ne!(Secret::fresh().unwrap().derive(b"frames r1"), a.derive(b"frames r1"));
    }

    /// The value the Python package's SipHash gives too (`python3 -m
    /// swarm_robot.proof`), and a proof is bound to token, slot and
    /// publisher alike.
    #[test]
    fn a_proof_is_siphash_of_the_publisher_under_token_and_slot() {
        let (token, publisher) = (0x0123_4567_89ab_cdef, 0x0011_2233_4455_6677_8899_aabb_ccdd_eeff_u128);
        assert_eq!(proof(token, 3, publisher), 0xc26b_1d23_c276_696f);
        assert_ne!(proof(token, 3, publisher), proof(token, 3, publisher + 1));
        assert_ne!(proof(token, 3, publisher), proof(token, 4, publisher));
        assert_ne!(proof(token, 3, publisher), proof(token ^ 1, 3, publisher));
    }

    #[test]
    fn activation_lines_round_trip() {
        let a = Activation { slot: 17, heading: 0.25, seed: u64::MAX - 3, token: 0xdead_beef };
        assert_eq!(Activation::read(a.line().as_bytes()).unwrap(), Some(a));
        assert_eq!(Activation::read(&b""[..]).unwrap(), None);
        let e = Activation::read(&b"x y z\n"[..]).unwrap_err();
        assert_eq!(e.to_string(), "stdin: expected `SLOT HEADING_BITS SEED TOKEN`, got \"x y z\"");
        assert!(Activation::read(&b"1 0 5\n"[..]).is_err(), "a token is required");
    }

    /// A slot's seed is the same in every run of its seed and differs by
    /// slot and by run seed.
    #[test]
    fn a_robots_seed_is_its_own_and_replays_with_the_run() {
        assert_eq!(robot_seed(1, 0), robot_seed(1, 0));
        assert_ne!(robot_seed(1, 0), robot_seed(1, 1));
        assert_ne!(robot_seed(1, 0), robot_seed(2, 0));
        let seeds: std::collections::HashSet<u64> = (0..1000).map(|slot| robot_seed(7, slot)).collect();
        assert_eq!(seeds.len(), 1000);
    }
}
