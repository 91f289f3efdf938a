"""The calibration problem of emgpipe solved by scipy.optimize.least_squares(method='trf').

Peer of `cargo bench -p emgpipe-calibrate --bench calibrate_vs_scipy`, which exports the
problem (samples, nominal values, start, bounds, model constants) into a folder and runs this
script on it:

    python3 pipeline/calibrate/benches/calibrate_scipy.py <export dir>

The model is written here independently of the Rust code, from the equations (paper 000
Eq. 1-9, Thelen 2003 curves, rigid tendon; the exported per-sample offsets of the multi-joint
geometry, tied columns and the Gaussian prior as residual rows when the problem has them), with forward-mode derivatives so `jac` is exact (an analytic
Jacobian, as the Rust side has): by default the lean sparse class S (only each intermediate's
non-zero derivative columns, as 1-D arrays), or with a second argument "dense" the class D,
which carries (m, 7) arrays through every operation (several times slower). Prints one JSON line: cost, nfev, njev, time, status, and the Jacobian check against the
Rust Jacobian exported at the start.
"""

import json
import sys
import time

import numpy as np
from scipy.optimize import least_squares


class D:
    """A value array with its derivative array w.r.t. k parameters (shape (m, k))."""

    def __init__(self, v, d):
        self.v, self.d = v, d

    @staticmethod
    def lift(x, like):
        if isinstance(x, D):
            return x
        v = np.broadcast_to(np.asarray(x, dtype=float), like.v.shape).copy()
        return D(v, np.zeros_like(like.d))

    def __add__(self, o):
        o = D.lift(o, self)
        return D(self.v + o.v, self.d + o.d)

    __radd__ = __add__

    def __sub__(self, o):
        o = D.lift(o, self)
        return D(self.v - o.v, self.d - o.d)

    def __rsub__(self, o):
        return D.lift(o, self) - self

    def __neg__(self):
        return D(-self.v, -self.d)

    def __mul__(self, o):
        o = D.lift(o, self)
        return D(self.v * o.v, self.d * o.v[:, None] + o.d * self.v[:, None])

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = D.lift(o, self)
        return D(self.v / o.v, (self.d * o.v[:, None] - o.d * self.v[:, None]) / (o.v**2)[:, None])

    def __rtruediv__(self, o):
        return D.lift(o, self) / self

    def exp(self):
        e = np.exp(self.v)
        return D(e, self.d * e[:, None])

    def expm1(self):
        return D(np.expm1(self.v), self.d * np.exp(self.v)[:, None])

    def sqrt(self):
        s = np.sqrt(self.v)
        return D(s, self.d / (2 * s)[:, None])

    def sin(self):
        return D(np.sin(self.v), self.d * np.cos(self.v)[:, None])

    def where(mask, a, b):
        return D(np.where(mask, a.v, b.v), np.where(mask[:, None], a.d, b.d))


class S:
    """A value array with sparse derivatives: {parameter index: array}. Most intermediates of
    the model depend on one to three of a muscle's seven parameters (the activation only on A,
    the geometry only on C0-C2, the pennation width on lo_m and psi_o), so carrying only the
    non-zero derivative columns as 1-D arrays is the lean numpy Jacobian; the dense class D
    carries (m, 7) arrays through every operation."""

    def __init__(self, v, d):
        self.v, self.d = v, d

    @staticmethod
    def lift(x, like):
        return x if isinstance(x, S) else S(np.broadcast_to(np.asarray(x, dtype=float), like.v.shape), {})

    def _combine(self, o, fa, fb):
        d = {}
        for k, g in self.d.items():
            d[k] = fa(g)
        for k, g in o.d.items():
            d[k] = d[k] + fb(g) if k in d else fb(g)
        return d

    def __add__(self, o):
        if not isinstance(o, S):
            return S(self.v + o, self.d)
        return S(self.v + o.v, self._combine(o, lambda g: g, lambda g: g))

    __radd__ = __add__

    def __sub__(self, o):
        if not isinstance(o, S):
            return S(self.v - o, self.d)
        return S(self.v - o.v, self._combine(o, lambda g: g, lambda g: -g))

    def __rsub__(self, o):
        return S(o - self.v, {k: -g for k, g in self.d.items()})

    def __neg__(self):
        return S(-self.v, {k: -g for k, g in self.d.items()})

    def __mul__(self, o):
        if not isinstance(o, S):
            return S(self.v * o, {k: g * o for k, g in self.d.items()})
        return S(self.v * o.v, self._combine(o, lambda g: g * o.v, lambda g: g * self.v))

    __rmul__ = __mul__

    def __truediv__(self, o):
        if not isinstance(o, S):
            return S(self.v / o, {k: g / o for k, g in self.d.items()})
        inv = 1.0 / o.v
        q = self.v * inv
        return S(q, self._combine(o, lambda g: g * inv, lambda g: -g * q * inv))

    def __rtruediv__(self, o):
        inv = 1.0 / self.v
        q = o * inv
        return S(q, {k: -g * q * inv for k, g in self.d.items()})

    def _chain(self, v, dv):
        return S(v, {k: g * dv for k, g in self.d.items()})

    def exp(self):
        e = np.exp(self.v)
        return self._chain(e, e)

    def expm1(self):
        return self._chain(np.expm1(self.v), np.exp(self.v))

    def sqrt(self):
        r = np.sqrt(self.v)
        return self._chain(r, 0.5 / r)

    def sin(self):
        return self._chain(np.sin(self.v), np.cos(self.v))

    def where(mask, a, b):
        d = {}
        for k in set(a.d) | set(b.d):
            ga = a.d.get(k, 0.0)
            gb = b.d.get(k, 0.0)
            d[k] = np.where(mask, ga, gb)
        return S(np.where(mask, a.v, b.v), d)


def muscle_torque(p, slack, c, u, q, qd, offset=(0.0, 0.0, 0.0)):
    """-F*r of one muscle for parameters p (list of 7 D) over all samples. `offset`: what the
    fixed multi-joint terms add to the length, the moment arm and the musculotendon velocity
    (the second joint's part), per sample."""
    fmax, psi, lo, shape, c0, c1, c2 = p
    off_length, off_arm, off_rate = offset
    Dual = type(fmax)
    # Eq. 1
    act = (shape * u).expm1() / shape.expm1()
    # Eq. 6-8 with the fixed terms
    lmt = c0 + (c1 + c2 * q) * q + off_length
    r = c1 + c2 * (2.0 * q) + off_arm
    along = lmt - slack
    width = lo * psi.sin()
    fiber = (along * along + width * width).sqrt()
    cos = along / fiber
    # Eq. 4
    lo_now = lo * ((1.0 - act) * c["gamma"] + 1.0)
    lt = fiber / lo_now
    # Rigid tendon: dl_m/dt = cos(psi) * (r * dtheta/dt + the second joint's part)
    vt = (cos * r * qd + cos * off_rate) / (lo * c["vmax"])
    # Thelen 2003 curves
    dl = lt - 1.0
    fl = (-(dl * dl) / c["width"]).exp()
    k = c["kpe"]
    fp_raw = (dl * k / c["e0"]).expm1() / np.expm1(k)
    zero = Dual.lift(0.0, lt)
    fp = Dual.where(lt.v > 1.0, fp_raw, zero)
    a_clamped = Dual.where(act.v < 0, zero, Dual.where(act.v > 1, Dual.lift(1.0, act), act))
    cc = a_clamped * 0.75 + 0.25
    af, flen = c["af"], c["flen"]
    short = (cc + vt) / (cc - vt / af)
    kk = vt * (2.0 + 2.0 / af) / (flen - 1.0)
    lengthen = (cc + kk * flen) / (cc + kk)
    fv = Dual.where(vt.v <= 0, Dual.where(vt.v <= -cc.v, zero, short), lengthen)
    force = fmax * (fl * fv * act + fp) * cos
    tau = -(force * r)
    slack_mask = along.v <= 0
    return Dual.where(slack_mask, zero, tau)


def main(folder, jacobian="lean"):
    meta = json.load(open(f"{folder}/problem.json"))
    m = meta["samples"]
    units = meta["units"]
    rows_in_file = units + 4 + (3 * units if meta["offsets"] else 0)
    arrays = np.fromfile(f"{folder}/samples.f64", dtype="<f8").reshape(rows_in_file, m)
    u = arrays[0:units]
    q, qd, tau_measured, weight = arrays[units : units + 4]
    if meta["offsets"]:
        base = units + 4
        offsets = [
            (arrays[base + k], arrays[base + units + k], arrays[base + 2 * units + k])
            for k in range(units)
        ]
    else:
        offsets = [(0.0, 0.0, 0.0)] * units
    root_w = np.sqrt(weight)
    nominal = np.array(meta["nominal"])
    # Each solver column scales its member parameters by one factor of their nominal values
    # (a muscle group's Fmax tied into one strength factor).
    columns = meta["columns"]
    lower, upper, x0 = np.array(meta["lower"]), np.array(meta["upper"]), np.array(meta["x0"])
    c = meta["curves"]
    groups = meta["extensor"]
    slack = meta["tendon_slack_lengths_m"]
    # The Gaussian prior: 0.5 * sum(precision * (x - 1)^2), as residual rows.
    root_precision = np.sqrt(np.array(meta["prior_precision"]))
    prior_rows = np.flatnonzero(root_precision > 0)
    n = len(columns)
    column = {j: i for i, members in enumerate(columns) for j in members}

    def evaluate(x, want_jac, mode=jacobian, with_prior=True):
        full = nominal.copy()
        for i, members in enumerate(columns):
            for j in members:
                full[j] = nominal[j] * x[i]
        flex = np.zeros(m)
        ext = np.zeros(m)
        grads = []
        for mu in range(units):
            params = []
            for k in range(7):
                j = 7 * mu + k
                if mode == "dense":
                    d = np.zeros((m, 7))
                    d[:, k] = 1.0
                    params.append(D(np.full(m, full[j]), d))
                else:
                    params.append(S(np.full(m, full[j]), {k: np.ones(m)}))
            t = muscle_torque(params, slack[mu], c, u[mu], q, qd, offsets[mu])
            (ext if groups[mu] else flex)[:] += t.v
            if mode == "dense":
                grads.append(t.d)
            else:
                g = np.zeros((m, 7))
                for k, column_k in t.d.items():
                    g[:, k] = column_k
                grads.append(g)
        tau = np.abs(flex) - np.abs(ext)
        r = root_w * (tau - tau_measured)
        if with_prior and len(prior_rows):
            r = np.concatenate([r, root_precision[prior_rows] * (x[prior_rows] - 1.0)])
        if not want_jac:
            return r
        jac = np.zeros((m, n))
        flex_sign = np.where(flex >= 0, 1.0, -1.0)
        ext_sign = np.where(ext > 0, -1.0, 1.0)
        for mu in range(units):
            sign = ext_sign if groups[mu] else flex_sign
            for k in range(7):
                j = 7 * mu + k
                if j in column:
                    jac[:, column[j]] += root_w * sign * grads[mu][:, k] * nominal[j]
        if with_prior and len(prior_rows):
            prior_jac = np.zeros((len(prior_rows), n))
            prior_jac[np.arange(len(prior_rows)), prior_rows] = root_precision[prior_rows]
            jac = np.vstack([jac, prior_jac])
        return r, jac

    # Independent check of the Rust Jacobian at the start.
    rust_jac = np.fromfile(f"{folder}/jacobian_at_start.f64", dtype="<f8").reshape(-1, n)
    rows = rust_jac.shape[0]
    _, jac0 = evaluate(x0, True, with_prior=False)
    scale = np.abs(jac0[:rows]).max()
    jac_error = float(np.abs(jac0[:rows] - rust_jac).max() / scale)

    # Where scipy's time goes: one residual+Jacobian evaluation and one thin SVD of J, as its
    # 'trf' does every iteration (timed once each, on the start).
    t = time.perf_counter()
    evaluate(x0, True)
    jacobian_eval_s = time.perf_counter() - t
    t = time.perf_counter()
    np.linalg.svd(jac0, full_matrices=False)
    svd_s = time.perf_counter() - t
    # The other Jacobian code, once, for comparison (and as a second check of the first).
    other = "dense" if jacobian == "lean" else "lean"
    t = time.perf_counter()
    _, jac_other = evaluate(x0, True, other, with_prior=False)
    other_eval_s = time.perf_counter() - t
    other_difference = float(np.abs(jac_other - jac0).max() / np.abs(jac0).max())

    settings = meta["solver"]
    started = time.perf_counter()
    result = least_squares(
        lambda x: evaluate(x, False),
        x0,
        jac=lambda x: evaluate(x, True)[1],
        bounds=(lower, upper),
        method="trf",
        x_scale="jac",
        ftol=settings["cost_tolerance"],
        xtol=settings["step_tolerance"],
        gtol=settings["gradient_tolerance"],
        max_nfev=settings["max_evaluations"],
    )
    elapsed = time.perf_counter() - started
    print(
        json.dumps(
            {
                "cost": float(result.cost),
                "nfev": int(result.nfev),
                "njev": int(result.njev),
                "time_s": elapsed,
                "status": int(result.status),
                "message": result.message,
                "jacobian_max_relative_difference": jac_error,
                "jacobian_eval_s": jacobian_eval_s,
                "svd_s": svd_s,
                "jacobian": jacobian,
                "other_jacobian": other,
                "other_jacobian_eval_s": other_eval_s,
                "other_jacobian_max_relative_difference": other_difference,
                "scipy": __import__("scipy").__version__,
                "numpy": np.__version__,
            }
        )
    )


if __name__ == "__main__":
    # The Jacobian code: "lean" (sparse forward mode, the default) or "dense" (the D class).
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "lean")
