//! The one error type of the core: every refusal names the argument and the problem.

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

pub type Result<T> = std::result::Result<T, InvalidInput>;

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
