//! A seeded, platform-independent random number generator (ChaCha8).
//!
//! `StdRng` is documented as non-portable, so fathom names its generator: the same seed gives the
//! same numbers on every machine and every release of fathom. Normal samples use the Box–Muller
//! transform on two uniforms, written here so that the stream is fixed by this file alone.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

use crate::Float;

/// fathom's random number generator: ChaCha8 seeded from a `u64`.
#[derive(Clone, Debug)]
pub struct Rng {
    inner: ChaCha8Rng,
}

impl Rng {
    /// A generator whose stream is fixed by `seed`.
    pub fn seed(seed: u64) -> Self {
        Rng {
            inner: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The next raw 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// A uniform `f64` in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.inner.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform value in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// A uniform integer in `0..n` (`n > 0`), without modulo bias.
    pub fn below(&mut self, n: u64) -> u64 {
        assert!(n > 0, "Rng::below: n must be positive");
        let zone = u64::MAX - (u64::MAX % n);
        loop {
            let v = self.inner.next_u64();
            if v < zone {
                return v % n;
            }
        }
    }

    /// Shuffles `v` in place (Fisher–Yates from the end: for `i = n−1 … 1`, swap `i` with
    /// `below(i + 1)`), a uniform permutation.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i as u64 + 1) as usize;
            v.swap(i, j);
        }
    }

    /// A standard normal sample (Box–Muller, one value per call; the pair's second value is dropped
    /// so that the stream does not depend on call parity).
    pub fn normal(&mut self) -> f64 {
        loop {
            let u1 = self.next_f64();
            if u1 > 0.0 {
                let u2 = self.next_f64();
                return (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
            }
        }
    }

    /// `n` uniform values in `[lo, hi)`.
    pub fn uniform_vec<T: Float>(&mut self, n: usize, lo: f64, hi: f64) -> Vec<T> {
        (0..n).map(|_| T::from_f64(self.uniform(lo, hi))).collect()
    }

    /// `n` normal values with the given mean and standard deviation.
    pub fn normal_vec<T: Float>(&mut self, n: usize, mean: f64, std: f64) -> Vec<T> {
        (0..n)
            .map(|_| T::from_f64(mean + std * self.normal()))
            .collect()
    }

    /// The generator's full state as bytes (seed, stream and word position), for checkpoints.
    pub fn state(&self) -> [u8; 48] {
        let mut out = [0u8; 48];
        out[..32].copy_from_slice(&self.inner.get_seed());
        out[32..40].copy_from_slice(&self.inner.get_stream().to_le_bytes());
        out[40..48].copy_from_slice(&(self.inner.get_word_pos() as u64).to_le_bytes());
        out
    }

    /// Restores a state returned by [`Rng::state`].
    pub fn from_state(state: &[u8; 48]) -> Self {
        let mut seed = [0u8; 32];
        seed.copy_from_slice(&state[..32]);
        let mut inner = ChaCha8Rng::from_seed(seed);
        inner.set_stream(u64::from_le_bytes(state[32..40].try_into().unwrap()));
        inner.set_word_pos(u64::from_le_bytes(state[40..48].try_into().unwrap()) as u128);
        Rng { inner }
    }
}

/// SplitMix64's finaliser: mixes a 64-bit value into a well-spread one (for deriving independent
/// seeds from `(seed, epoch, index)`-style tuples).
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_state_round_trips() {
        let mut a = Rng::seed(7);
        let mut b = Rng::seed(7);
        for _ in 0..10 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let saved = a.state();
        let x: Vec<f64> = (0..5).map(|_| a.normal()).collect();
        let mut c = Rng::from_state(&saved);
        let y: Vec<f64> = (0..5).map(|_| c.normal()).collect();
        assert_eq!(x, y);
        assert_ne!(Rng::seed(8).next_u64(), Rng::seed(7).next_u64());
    }

    #[test]
    fn uniform_and_normal_moments() {
        let mut r = Rng::seed(1);
        let n = 200_000;
        let u: Vec<f64> = r.uniform_vec(n, -1.0, 3.0);
        let mean = u.iter().sum::<f64>() / n as f64;
        assert!((mean - 1.0).abs() < 0.02, "uniform mean {mean}");
        assert!(u.iter().all(|&v| (-1.0..3.0).contains(&v)));
        let g: Vec<f64> = r.normal_vec(n, 2.0, 0.5);
        let m = g.iter().sum::<f64>() / n as f64;
        let v = g.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n as f64;
        assert!(
            (m - 2.0).abs() < 0.01 && (v.sqrt() - 0.5).abs() < 0.01,
            "normal mean {m} std {}",
            v.sqrt()
        );
    }
}
