//! The range checks every stage's configuration makes before any work, with one wording: the
//! error names the field, its value and the allowed range (`emg_gain = 0: must be a finite
//! number > 0`), so a user reads the same kind of message whichever stage refused the setting.

/// `Ok` when `value` is a finite number > 0.
pub fn positive(field: &str, value: f64) -> Result<(), String> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(format!("{field} = {value}: must be a finite number > 0"))
    }
}

/// `Ok` when `value` is a finite number ≥ 0.
pub fn non_negative(field: &str, value: f64) -> Result<(), String> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(format!("{field} = {value}: must be a finite number ≥ 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checks_name_the_field_value_and_range() {
        assert_eq!(positive("rate_hz", 1e-9), Ok(()));
        assert_eq!(non_negative("gap_s", 0.0), Ok(()));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(
                positive("rate_hz", bad),
                Err(format!("rate_hz = {bad}: must be a finite number > 0"))
            );
        }
        for bad in [-1e-12, f64::NAN, f64::NEG_INFINITY] {
            assert_eq!(
                non_negative("gap_s", bad),
                Err(format!("gap_s = {bad}: must be a finite number ≥ 0"))
            );
        }
    }
}
