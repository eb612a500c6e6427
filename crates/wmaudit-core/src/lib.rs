//! wmaudit-core: the numerics of paired exact-reset audits, in pure Rust.
//!
//! Everything here is specified against a plain NumPy script (see `wmaudit.stats.reference`
//! in the Python package) and must reproduce it bit for bit: the RNG stream, the order of
//! floating-point sums, quantile interpolation and float32 threshold parsing.

pub mod bootstrap;
pub mod break_even;
pub mod digest;
pub mod error;
pub mod linalg;
pub mod matched;
pub mod quantile;
pub mod reduce;
pub mod rng;
pub mod selection;
pub mod stepdown;
pub mod threshold;

pub use error::{Error, InvalidInput, OutOfMemory, Result};
