//! What every filter's parameters share: the error of a value out of its range, and the range
//! checks. A leaf module: the filters, the harness and the calibration import it, and it imports
//! none of them.

/// A parameter out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value} {requirement}")]
pub struct ParamError {
    /// The parameter, as `filter.name`.
    pub key: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub requirement: &'static str,
}

/// `Ok` when `value` is finite and > 0.
pub(crate) fn positive(key: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            key,
            value,
            requirement: "must be finite and > 0",
        })
    }
}

/// `Ok` when `value` is finite and ≥ 0.
pub(crate) fn non_negative(key: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            key,
            value,
            requirement: "must be finite and ≥ 0",
        })
    }
}
