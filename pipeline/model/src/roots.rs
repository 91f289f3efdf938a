//! Bisection on a bracket, for the monotone scalar equations of the model (the fiber–tendon
//! force balance of the elastic-tendon option) and of the stages built on it (the simulated
//! task's excursion, the μ bound of the OFAC analysis). Bisection is used where the bracket is
//! known and Newton's method could leave it; a dozen lines did not justify a root-finding crate.

/// Halves the bracket `[low, high]` up to `iterations` times, keeping the half whose upper end
/// satisfies `above` (true at `high`, false at `low`, for a monotone predicate); with a positive
/// `relative_tolerance` it stops early once `high − low ≤ relative_tolerance·high`, with 0 it
/// always takes all `iterations`. Returns the final `(low, high)`.
#[inline]
pub fn bisect(
    mut low: f64,
    mut high: f64,
    iterations: usize,
    relative_tolerance: f64,
    above: impl Fn(f64) -> bool,
) -> (f64, f64) {
    for _ in 0..iterations {
        let mid = 0.5 * (low + high);
        if above(mid) {
            high = mid;
        } else {
            low = mid;
        }
        if relative_tolerance > 0.0 && high - low <= relative_tolerance * high {
            break;
        }
    }
    (low, high)
}

#[cfg(test)]
mod tests {
    use super::bisect;

    #[test]
    fn the_bracket_closes_on_the_root_of_a_monotone_predicate() {
        // x³ = 2 on [0, 2]: the bracket holds ∛2 and shrinks by half per step.
        let (low, high) = bisect(0.0, 2.0, 10, 0.0, |x| x * x * x >= 2.0);
        let root = 2f64.cbrt();
        assert!(low < root && root <= high);
        assert_eq!(high - low, 2.0 / 1024.0);
        // The relative tolerance stops it early: 2·2⁻ⁿ ≤ 1e-3·high after n = 11 steps.
        let (low, high) = bisect(0.0, 2.0, 200, 1e-3, |x| x * x * x >= 2.0);
        assert!(high - low <= 1e-3 * high && high - low > 0.5e-3 * high);
        // Without a tolerance it runs until the bracket is two neighbouring floats.
        let (low, high) = bisect(0.0, 2.0, 200, 0.0, |x| x * x * x >= 2.0);
        assert!(high - low <= f64::EPSILON * high);
    }
}
