//! The errors of the core: every refusal names the argument and the problem.

/// A rejected input. `argument` is the name the caller used (for example `"effects"`), so a
/// binding can turn it into a message such as `effects: contains NaN at index 3`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{argument}: {problem}")]
pub struct InvalidInput {
    pub argument: String,
    pub problem: String,
}

impl InvalidInput {
    pub fn new(argument: impl Into<String>, problem: impl Into<String>) -> Self {
        Self { argument: argument.into(), problem: problem.into() }
    }
}

/// A buffer sized by the caller's counts that the allocator refused: `argument` is the count
/// that asked for it, `purpose` what the buffer holds.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{argument}: cannot reserve {bytes} bytes for {purpose}")]
pub struct OutOfMemory {
    pub argument: String,
    pub bytes: u128,
    pub purpose: String,
}

impl OutOfMemory {
    /// The refusal of `len` values of `T`.
    pub fn of<T>(argument: impl Into<String>, len: usize, purpose: impl Into<String>) -> Self {
        let bytes = len as u128 * std::mem::size_of::<T>() as u128;
        Self { argument: argument.into(), bytes, purpose: purpose.into() }
    }
}

/// Everything a core computation can fail with.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    InvalidInput(#[from] InvalidInput),
    #[error(transparent)]
    OutOfMemory(#[from] OutOfMemory),
}

pub type Result<T, E = InvalidInput> = std::result::Result<T, E>;

/// An empty vector with room for exactly `len` values, or the refusal naming `argument`: the
/// allocator's failure becomes an error instead of aborting the process.
pub fn reserve<T>(argument: &str, len: usize, purpose: &str) -> Result<Vec<T>, OutOfMemory> {
    let mut out = Vec::new();
    out.try_reserve_exact(len).map_err(|_| OutOfMemory::of::<T>(argument, len, purpose))?;
    Ok(out)
}

/// Refuse NaN and infinities, naming the first offending position.
pub fn require_finite(argument: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => {
            Err(InvalidInput::new(argument, format!("contains a non-finite value ({}) at flat index {i}", values[i])))
        }
    }
}

pub fn require_nonempty(argument: &str, len: usize) -> Result<()> {
    if len == 0 {
        Err(InvalidInput::new(argument, "is empty"))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_impossible_reservation_is_an_error() {
        let err = reserve::<f64>("reps", 1 << 60, "the replicates").unwrap_err();
        assert_eq!(err.to_string(), "reps: cannot reserve 9223372036854775808 bytes for the replicates");
        assert_eq!(reserve::<u8>("rows", 16, "a mask").unwrap().capacity(), 16);
    }
}
