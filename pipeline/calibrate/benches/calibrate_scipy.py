"""The calibration problem of emgpipe solved by scipy.optimize.least_squares(method='trf').

Peer of `cargo bench -p emgpipe-calibrate --bench calibrate_vs_scipy`, which exports the
problem (samples, nominal values, start, bounds, model constants) into a folder and runs this
script on it:

    python3 pipeline/calibrate/benches/calibrate_scipy.py <export dir>

The model is written here independently of the Rust code, from the equations (paper 000
Eq. 1-9, Thelen 2003 curves, rigid tendon), with forward-mode derivatives carried by a small
dual-number class over numpy arrays, so `jac` is exact (an analytic Jacobian, as the Rust side
has). Prints one JSON line: cost, nfev, njev, time, status, and the Jacobian check against the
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


def muscle_torque(p, slack, c, u, q, qd):
    """-F*r of one muscle for parameters p (list of 7 D) over all samples."""
    fmax, psi, lo, shape, c0, c1, c2 = p
    # Eq. 1
    act = (shape * u).expm1() / shape.expm1()
    # Eq. 6-8
    lmt = c0 + (c1 + c2 * q) * q
    r = c1 + c2 * (2.0 * q)
    along = lmt - slack
    width = lo * psi.sin()
    fiber = (along * along + width * width).sqrt()
    cos = along / fiber
    # Eq. 4
    lo_now = lo * ((1.0 - act) * c["gamma"] + 1.0)
    lt = fiber / lo_now
    vt = cos * r * qd / (lo * c["vmax"])
    # Thelen 2003 curves
    dl = lt - 1.0
    fl = (-(dl * dl) / c["width"]).exp()
    k = c["kpe"]
    fp_raw = (dl * k / c["e0"]).expm1() / np.expm1(k)
    zero = D.lift(0.0, lt)
    fp = D.where(lt.v > 1.0, fp_raw, zero)
    a_clamped = D.where(act.v < 0, zero, D.where(act.v > 1, D.lift(1.0, act), act))
    cc = a_clamped * 0.75 + 0.25
    af, flen = c["af"], c["flen"]
    short = (cc + vt) / (cc - vt / af)
    kk = vt * (2.0 + 2.0 / af) / (flen - 1.0)
    lengthen = (cc + kk * flen) / (cc + kk)
    fv = D.where(vt.v <= 0, D.where(vt.v <= -cc.v, zero, short), lengthen)
    force = fmax * (fl * fv * act + fp) * cos
    tau = -(force * r)
    slack_mask = along.v <= 0
    return D.where(slack_mask, zero, tau)


def main(folder):
    meta = json.load(open(f"{folder}/problem.json"))
    m = meta["samples"]
    arrays = np.fromfile(f"{folder}/samples.f64", dtype="<f8").reshape(10, m)
    u = arrays[0:6]
    q, qd, tau_measured, weight = arrays[6], arrays[7], arrays[8], arrays[9]
    root_w = np.sqrt(weight)
    nominal = np.array(meta["nominal"])
    free = meta["free"]
    lower, upper, x0 = np.array(meta["lower"]), np.array(meta["upper"]), np.array(meta["x0"])
    c = meta["curves"]
    groups = meta["extensor"]  # 6 booleans
    slack = meta["tendon_slack_lengths_m"]
    n = len(free)
    column = {j: i for i, j in enumerate(free)}

    def evaluate(x, want_jac):
        full = nominal.copy()
        for i, j in enumerate(free):
            full[j] = nominal[j] * x[i]
        flex = np.zeros(m)
        ext = np.zeros(m)
        grads = []
        for mu in range(6):
            params = []
            for k in range(7):
                j = 7 * mu + k
                d = np.zeros((m, 7))
                d[:, k] = 1.0
                params.append(D(np.full(m, full[j]), d))
            t = muscle_torque(params, slack[mu], c, u[mu], q, qd)
            (ext if groups[mu] else flex)[:] += t.v
            grads.append(t.d)
        tau = np.abs(flex) - np.abs(ext)
        r = root_w * (tau - tau_measured)
        if not want_jac:
            return r
        jac = np.zeros((m, n))
        flex_sign = np.where(flex >= 0, 1.0, -1.0)
        ext_sign = np.where(ext > 0, -1.0, 1.0)
        for mu in range(6):
            sign = ext_sign if groups[mu] else flex_sign
            for k in range(7):
                j = 7 * mu + k
                if j in column:
                    jac[:, column[j]] = root_w * sign * grads[mu][:, k] * nominal[j]
        return r, jac

    # Independent check of the Rust Jacobian at the start.
    rust_jac = np.fromfile(f"{folder}/jacobian_at_start.f64", dtype="<f8").reshape(-1, n)
    rows = rust_jac.shape[0]
    _, jac0 = evaluate(x0, True)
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
                "scipy": __import__("scipy").__version__,
                "numpy": np.__version__,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
