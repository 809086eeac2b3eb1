//! Property tests with a fixed seed: the test command gives the same cases on every run and
//! machine, so CI cannot fail by the draw. `PROPTEST_RNG_SEED=<u64>` explores other cases
//! (a failure found that way is a new deterministic test or a regression-file entry).

use proptest::test_runner::{Config, RngSeed};

/// Seed used when `PROPTEST_RNG_SEED` is unset.
const SEED: u64 = 0x0ca1_1b5e_ed00_0001;

pub fn config(cases: u32) -> Config {
    let mut c = Config::with_cases(cases);
    if matches!(c.rng_seed, RngSeed::Random) {
        c.rng_seed = RngSeed::Fixed(SEED);
    }
    c
}
