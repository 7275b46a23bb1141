//! The simulator's random numbers: one seedable generator ([`SimRng`], xoshiro256++ from
//! `rand_xoshiro`, seeded through [`seeded`]) for the noise of the simulated sensors, the world and the
//! injected faults, drawn with `rand`'s uniform and `rand_distr`'s normal distributions; and a 64-bit
//! mixing hash ([`mix64`]) for keys that must be a pure function of their inputs (per-pixel
//! textures, per-frame noise selection, per-seed generators). Same seed, same numbers: a simulated run
//! is a pure function of its config and seed.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The simulator's generator: xoshiro256++ (256 bits of state, period 2²⁵⁶ − 1, passes BigCrush). Draw
/// uniform numbers with `rand::RngExt::random`, normal ones with `rand_distr::StandardNormal`.
pub type SimRng = Xoshiro256PlusPlus;

/// A generator seeded with `seed` (`SeedableRng::seed_from_u64`: the 64-bit seed expanded into the
/// 256-bit state by SplitMix64, so that nearby seeds give unrelated streams).
pub fn seeded(seed: u64) -> SimRng {
    SimRng::seed_from_u64(seed)
}

/// A 64-bit mixing hash (SplitMix64's finaliser, a bijection with full avalanche): a pure function of
/// its input, not a generator. It makes deterministic keys out of seeds and indices: the texture
/// lattice's values at each node, a frame's noise offset and exposure level, the seed of a
/// per-frame or per-poster [`SimRng`].
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, RngExt};
    use rand_distr::StandardNormal;

    #[test]
    fn mix64_is_splitmix64s_finaliser() {
        // SplitMix64 (Steele, Lea, Flood 2014) seeded with 0 outputs mix64(0x9E3779B97F4A7C15) first:
        // 0xE220A8397B1DCDAF, the published first output.
        assert_eq!(mix64(0x9E37_79B9_7F4A_7C15), 0xE220_A839_7B1D_CDAF);
        assert_eq!(mix64(0), 0);
    }

    #[test]
    fn seeded_generators_repeat_and_differ_by_seed() {
        let (mut a, mut b, mut c) = (seeded(7), seeded(7), seeded(8));
        let xa: Vec<u64> = (0..8).map(|_| a.next_u64()).collect();
        let xb: Vec<u64> = (0..8).map(|_| b.next_u64()).collect();
        let xc: Vec<u64> = (0..8).map(|_| c.next_u64()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
        // Moments of 100 000 draws: uniform mean 1/2, variance 1/12; normal mean 0, variance 1 (each
        // within 5 standard errors).
        let n = 100_000.0;
        let u: Vec<f64> = (0..100_000).map(|_| a.random::<f64>()).collect();
        let g: Vec<f64> = (0..100_000)
            .map(|_| a.sample::<f64, _>(StandardNormal))
            .collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / n;
        let var = |v: &[f64], m: f64| v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
        assert!(u.iter().all(|x| (0.0..1.0).contains(x)));
        assert!((mean(&u) - 0.5).abs() < 5.0 * (1.0f64 / 12.0 / n).sqrt());
        assert!((var(&u, 0.5) - 1.0 / 12.0).abs() < 5.0 * (1.0f64 / 180.0 / n).sqrt());
        assert!(mean(&g).abs() < 5.0 / n.sqrt());
        assert!((var(&g, 0.0) - 1.0).abs() < 5.0 * (2.0 / n).sqrt());
    }
}
