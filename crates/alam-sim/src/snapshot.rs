//! Snapshots of a batch's whole state (rapier's worlds, controllers, random streams, clocks),
//! so that training checkpoints go on exactly where they stopped instead of rebuilding the
//! envs (every env restarting at once would synchronise their episodes).

use std::ops::{Deref, DerefMut};

use chacha20::ChaCha12Rng;
use rand::SeedableRng;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The random stream of one env: `rand`'s `StdRng` algorithm (ChaCha12, the same stream for a
/// seed) by name, so that its state can be saved and restored exactly; `Clone` copies it.
#[derive(Debug)]
pub struct EnvRng(ChaCha12Rng);

impl Deref for EnvRng {
    type Target = ChaCha12Rng;
    fn deref(&self) -> &ChaCha12Rng {
        &self.0
    }
}

// `rand_core` makes a `DerefMut` to a generator a generator (`Rng`, `RngExt`).
impl DerefMut for EnvRng {
    fn deref_mut(&mut self) -> &mut ChaCha12Rng {
        &mut self.0
    }
}

impl Clone for EnvRng {
    fn clone(&self) -> Self {
        Self(ChaCha12Rng::deserialize_state(&self.0.serialize_state()))
    }
}

impl SeedableRng for EnvRng {
    type Seed = [u8; 32];
    fn from_seed(seed: [u8; 32]) -> Self {
        Self(ChaCha12Rng::from_seed(seed))
    }
}

/// Its key, stream and word position (49 bytes).
impl Serialize for EnvRng {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize_state().to_vec().serialize(s)
    }
}

impl<'de> Deserialize<'de> for EnvRng {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let bytes = Vec::<u8>::deserialize(d)?;
        let state: [u8; 49] = bytes
            .try_into()
            .map_err(|b: Vec<u8>| serde::de::Error::custom(format!("a random stream is 49 bytes, got {}", b.len())))?;
        Ok(Self(ChaCha12Rng::deserialize_state(&state)))
    }
}

/// Serde for `[[f32; A]; K]` with a const-generic `A` (serde derives arrays of literal size only).
pub mod array_rows {
    use super::*;

    /// Writes the rows as a sequence of sequences.
    pub fn serialize<S: Serializer, const A: usize, const K: usize>(
        rows: &[[f32; A]; K],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        rows.iter().map(|r| r.as_slice()).collect::<Vec<_>>().serialize(s)
    }

    /// Reads `K` rows of `A` values.
    pub fn deserialize<'de, D: Deserializer<'de>, const A: usize, const K: usize>(
        d: D,
    ) -> Result<[[f32; A]; K], D::Error> {
        let rows = Vec::<Vec<f32>>::deserialize(d)?;
        let bad = || serde::de::Error::custom(format!("expected {K} rows of {A} values"));
        if rows.len() != K || rows.iter().any(|r| r.len() != A) {
            return Err(bad());
        }
        Ok(std::array::from_fn(|k| std::array::from_fn(|a| rows[k][a])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, RngExt};

    #[test]
    fn env_rng_is_std_rng_by_name_and_its_state_round_trips() {
        let (mut a, mut b) = (StdRng::seed_from_u64(7), EnvRng::seed_from_u64(7));
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let _: f32 = b.random(); // mid-block
        let mut c = b.clone();
        let mut d: EnvRng = serde_json::from_str(&serde_json::to_string(&b).unwrap()).unwrap();
        for _ in 0..100 {
            let x = b.next_u64();
            assert_eq!((x, x), (c.next_u64(), d.next_u64()));
        }
    }
}
