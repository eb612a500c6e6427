//! NumPy-compatible random numbers: SeedSequence → PCG64 → `Generator` methods, plus the
//! exact parallel runner that reproduces one sequential stream on many threads.

mod generator;
mod kernels;
mod pcg64;
mod seed_sequence;
mod speculative;

pub use generator::{lemire_threshold_u32, uses_tail_shuffle, Generator, RNG_IDENTITY};
pub use pcg64::Pcg64;
pub use seed_sequence::{entropy_words, SeedSequence};
pub use speculative::{run_units, Segment};
