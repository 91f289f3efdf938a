//! Fixed-step classical Runge–Kutta (RK4). The controller holds its output over each step (a
//! 1 kHz zero-order hold, as the real controller), so a fixed step that is a whole fraction of
//! the controller period is the faithful scheme; the step-halving test states its accuracy.

/// One RK4 step of ẋ = f(x) over `dt`.
pub fn rk4_step<const N: usize>(
    x: &[f64; N],
    dt: f64,
    f: impl Fn(&[f64; N]) -> [f64; N],
) -> [f64; N] {
    let add = |a: &[f64; N], b: &[f64; N], h: f64| -> [f64; N] {
        std::array::from_fn(|i| a[i] + h * b[i])
    };
    let k1 = f(x);
    let k2 = f(&add(x, &k1, 0.5 * dt));
    let k3 = f(&add(x, &k2, 0.5 * dt));
    let k4 = f(&add(x, &k3, dt));
    std::array::from_fn(|i| x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rk4_is_fourth_order_on_a_harmonic_oscillator() {
        let f = |x: &[f64; 2]| [x[1], -x[0]];
        let error = |steps: usize| {
            let dt = 1.0 / steps as f64;
            let mut x = [1.0, 0.0];
            for _ in 0..steps {
                x = rk4_step(&x, dt, f);
            }
            (x[0] - 1f64.cos()).abs()
        };
        let ratio = error(50) / error(100);
        assert!(
            (14.0..18.0).contains(&ratio),
            "error ratio {ratio} (2⁴ = 16 expected)"
        );
    }
}
