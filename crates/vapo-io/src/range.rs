//! Range checks of config values: every message names the field, the range and the value.
//!
//! The ranges are generous (they catch unit mistakes, signs and NaN, not taste), and each
//! upper bound keeps a run from hanging or allocating without end.

/// `value` in `[lo, hi]` (NaN and infinities fail).
pub fn closed(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), String> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(format!("{field} must be in [{lo}, {hi}], got {value}"))
    }
}

/// `value` in `(lo, hi]`: above `lo`, which is excluded.
pub fn above(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), String> {
    if value > lo && value <= hi {
        Ok(())
    } else {
        Err(format!("{field} must be in ({lo}, {hi}], got {value}"))
    }
}

/// A count in `lo..=hi`.
pub fn count(field: &str, value: usize, lo: usize, hi: usize) -> Result<(), String> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(format!("{field} must be in {lo}..={hi}, got {value}"))
    }
}

/// A pose on the table, `[x, y, yaw]`: x and y within 2 m of the robot base, yaw within a
/// turn either way; errors name `field[i]`.
pub fn table_pose(field: &str, pose: &[f64; 3]) -> Result<(), String> {
    closed(&format!("{field}[0]"), pose[0], -2.0, 2.0)?;
    closed(&format!("{field}[1]"), pose[1], -2.0, 2.0)?;
    let turn = std::f64::consts::TAU;
    closed(&format!("{field}[2]"), pose[2], -turn, turn)
}

/// Finite bounds with `min[i] < max[i]` for each axis, every value within `[-limit, limit]`.
pub fn interval(field: &str, min: &[f64], max: &[f64], limit: f64) -> Result<(), String> {
    for (axis, (&lo, &hi)) in min.iter().zip(max).enumerate() {
        if !(lo.is_finite() && hi.is_finite() && lo < hi && lo >= -limit && hi <= limit) {
            return Err(format!(
                "{field} axis {axis}: needs finite min < max within [-{limit}, {limit}], got \
                 [{lo}, {hi}]"
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_infinity_and_out_of_range_values_are_named_with_their_field() {
        assert!(closed("a", 0.5, 0.0, 1.0).is_ok());
        let message = closed("physics.gravity", f64::NAN, 0.0, 100.0).unwrap_err();
        assert_eq!(message, "physics.gravity must be in [0, 100], got NaN");
        assert!(above("x", 0.0, 0.0, 1.0).is_err());
        assert!(above("x", f64::INFINITY, 0.0, f64::MAX).is_err());
        assert!(count("n", 0, 1, 3).is_err());
        assert!(interval("region", &[0.5, 0.4], &[0.3, -0.3], 2.0).is_err());
        assert!(interval("region", &[0.3, -0.3], &[0.5, 0.4], 2.0).is_ok());
    }
}
