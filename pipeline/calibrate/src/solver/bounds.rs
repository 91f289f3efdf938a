//! Box-constraint geometry for the trust-region reflective method: the Coleman–Li scaling
//! vector, distances to the bounds along a direction, and strict feasibility.

use nalgebra::DVector;

/// The Coleman–Li scaling vector `v` and its derivative `dv` (Coleman & Li 1996, §2).
///
/// For a component whose gradient points out of the box through a finite bound, `v` is the
/// distance to that bound (so the scaled step shrinks as the bound nears); otherwise `v = 1`.
/// `dv` is `∂v/∂x`: −1 towards an upper bound, +1 towards a lower, 0 for unscaled components.
pub fn coleman_li_scaling(
    x: &DVector<f64>,
    gradient: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let n = x.len();
    let mut v = DVector::from_element(n, 1.0);
    let mut dv = DVector::zeros(n);
    for i in 0..n {
        if gradient[i] < 0.0 && upper[i].is_finite() {
            v[i] = upper[i] - x[i];
            dv[i] = -1.0;
        } else if gradient[i] > 0.0 && lower[i].is_finite() {
            v[i] = x[i] - lower[i];
            dv[i] = 1.0;
        }
    }
    (v, dv)
}

/// The largest `t ≥ 0` with `x + t·s` inside the box, and which components reach their bound
/// there (+1 an upper bound, −1 a lower, 0 neither). `t = ∞` when `s` is zero.
pub fn step_to_bound(
    x: &DVector<f64>,
    s: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
) -> (f64, Vec<i8>) {
    let n = x.len();
    let mut stride = vec![f64::INFINITY; n];
    for i in 0..n {
        if s[i] != 0.0 {
            let to_lower = (lower[i] - x[i]) / s[i];
            let to_upper = (upper[i] - x[i]) / s[i];
            stride[i] = to_lower.max(to_upper).max(0.0);
        }
    }
    let t = stride.iter().copied().fold(f64::INFINITY, f64::min);
    let hits = (0..n)
        .map(|i| {
            if stride[i] == t && t.is_finite() {
                if s[i] > 0.0 {
                    1
                } else {
                    -1
                }
            } else {
                0
            }
        })
        .collect();
    (t, hits)
}

/// Whether every `x[i]` lies in `[lower[i], upper[i]]`.
pub fn in_bounds(x: &DVector<f64>, lower: &DVector<f64>, upper: &DVector<f64>) -> bool {
    x.iter()
        .zip(lower.iter().zip(upper.iter()))
        .all(|(&v, (&l, &u))| v >= l && v <= u)
}

/// Clips `x` into the box and moves components on a bound one ulp inside: the Coleman–Li
/// scaling of a component exactly on its bound is zero, which would freeze it for good.
pub fn strictly_feasible(
    x: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
) -> DVector<f64> {
    DVector::from_iterator(
        x.len(),
        (0..x.len()).map(|i| {
            let (l, u) = (lower[i], upper[i]);
            let v = x[i].clamp(l, u);
            if v <= l {
                l.next_up()
            } else if v >= u {
                u.next_down()
            } else {
                v
            }
        }),
    )
}

/// The positive `t` with `‖p + t·s‖ = radius`, for `‖p‖ ≤ radius` (the far end of the segment
/// inside the trust region).
pub fn trust_region_exit(p: &DVector<f64>, s: &DVector<f64>, radius: f64) -> f64 {
    let a = s.dot(s);
    if a == 0.0 {
        return f64::INFINITY;
    }
    let b = p.dot(s);
    let c = p.dot(p) - radius * radius;
    // Stable root of a·t² + 2b·t + c = 0 with c ≤ 0 (p inside): the positive one.
    let discriminant = (b * b - a * c).max(0.0).sqrt();
    if b >= 0.0 {
        -c / (b + discriminant).max(f64::MIN_POSITIVE)
    } else {
        (discriminant - b) / a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(values: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(values)
    }

    #[test]
    fn scaling_is_the_distance_to_the_bound_the_gradient_points_at() {
        let (scale, derivative) = coleman_li_scaling(
            &v(&[0.2, 0.5, 0.5]),
            &v(&[1.0, -2.0, 0.0]),
            &v(&[0.0, 0.0, 0.0]),
            &v(&[1.0, 2.0, 1.0]),
        );
        assert_eq!(scale.as_slice(), &[0.2, 1.5, 1.0]);
        assert_eq!(derivative.as_slice(), &[1.0, -1.0, 0.0]);
    }

    #[test]
    fn step_to_bound_finds_the_first_wall() {
        let (t, hits) = step_to_bound(
            &v(&[0.5, 0.5]),
            &v(&[1.0, -0.25]),
            &v(&[0.0, 0.0]),
            &v(&[1.0, 1.0]),
        );
        assert_eq!(t, 0.5);
        assert_eq!(hits, vec![1, 0]);
        let (t, _) = step_to_bound(&v(&[0.5]), &v(&[0.0]), &v(&[0.0]), &v(&[1.0]));
        assert!(t.is_infinite());
    }

    #[test]
    fn strictly_feasible_moves_off_the_bounds() {
        let x = strictly_feasible(&v(&[0.0, 3.0, 0.5]), &v(&[0.0, 0.0, 0.0]), &v(&[1.0; 3]));
        assert!(x[0] > 0.0 && x[0] < 1e-300);
        assert!(x[1] < 1.0 && x[1] > 1.0 - 1e-15);
        assert_eq!(x[2], 0.5);
    }

    #[test]
    fn trust_region_exit_lands_on_the_sphere() {
        let p = v(&[0.3, -0.1]);
        let s = v(&[1.0, 2.0]);
        let t = trust_region_exit(&p, &s, 1.0);
        assert!(t > 0.0);
        assert!(((&p + &s * t).norm() - 1.0).abs() < 1e-14);
    }
}
