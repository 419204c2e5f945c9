#!/usr/bin/env python3
"""Benchmark of the planner against CasADi + IPOPT on the same problem and grid.

Problem: swing-up (all links down -> all up) of the rig, Hermite-Simpson (separated) with
K intervals, free T, objective T + R * quadrature of u^2, |y|, |y'|, |u| from the rig's limits,
and every |joint rate| <= --max-rate (default 20 rad/s, the planner's default; 0: free).
CasADi gets its own model, written here from docs/model.md (absolute-angle mass matrix,
relative coordinates by S), so the comparison is also a check of the Rust model. Both
start from the same smooth guesses (cosine blend, T = each of --guesses, default 2.5 s) and
keep the lowest cost: the planner as one multi-start run (with its homotopy in R from
--homotopy-r, default R itself, i.e. none), IPOPT cold from each guess.
Prints both solve times (the planner's NLP time from its plan file, `nlp_seconds`) and T side
by side and the ratio. With several guesses, then start by start: the planner from each guess
alone against IPOPT from it, and the time ratio over the starts where both reached the same T
(|dT| < 1e-4 s), the comparison at the same answer. Then IPOPT once more, started
from the planner's solution: if it stays there (same T, few iterations), the planner's
optimum is a KKT point of IPOPT's own transcription and model too (an independent check of
T, whichever solver found the better optimum).

    launch-scripts/bench-planner [--rig FILE] [--R 0.1] [--intervals 30] [--max-rate 20]
                                 [--guesses 2.5[,T2..]] [--homotopy-r R0]
"""
import argparse, json, math, subprocess, sys, tempfile, time
from pathlib import Path

import casadi as ca
import yaml

ROOT = Path(__file__).resolve().parents[1]


def model(rig):
    links = rig["links"]; n = len(links); g = rig["gravity"]
    m = [l["mass"] for l in links]; L = [l["length"] for l in links]
    lc = [l["com"] for l in links]; I = [l["inertia"] for l in links]; c = [l["friction"] for l in links]
    above = [sum(m[k] for k in range(i + 1, n)) for i in range(n)]
    a = [[0.0] * n for _ in range(n)]
    for i in range(n):
        a[i][i] = m[i] * lc[i] ** 2 + I[i] + L[i] ** 2 * above[i]
        for j in range(i + 1, n):
            a[i][j] = a[j][i] = L[i] * (m[j] * lc[j] + L[j] * above[j])
    b = [m[i] * lc[i] + L[i] * above[i] for i in range(n)]
    x = ca.SX.sym("x", 2 * n + 3); u = ca.SX.sym("u")
    th = x[1:n + 1]; thd = x[n + 2:2 * n + 2]
    phi = [sum(th[k] for k in range(i + 1)) for i in range(n)]
    phid = [sum(thd[k] for k in range(i + 1)) for i in range(n)]
    M = ca.SX(n, n)
    for i in range(n):
        for j in range(n):
            M[i, j] = a[i][j] * ca.cos(phi[i] - phi[j])
    f = ca.SX(n, 1)
    for j in range(n):
        h = sum(a[j][k] * ca.sin(phi[j] - phi[k]) * phid[k] ** 2 for k in range(n) if k != j)
        f[j] = b[j] * (g * ca.sin(phi[j]) - ca.cos(phi[j]) * u) - h
    S = ca.DM([[1.0 if j <= i else 0.0 for j in range(n)] for i in range(n)])
    rhs = S.T @ f - ca.vertcat(*[c[i] * thd[i] for i in range(n)])
    thdd = ca.solve(S.T @ M @ S, rhs)
    xdot = ca.vertcat(x[n + 1:2 * n + 2], u, thdd, x[0])
    return n, ca.Function("f", [x, u], [xdot])


def casadi_solve(rig, R, K, t0, max_rate, init=None):
    n, f = model(rig); nx = 2 * n + 3; lim = rig["limits"]
    P = 2 * K + 1
    opti = ca.Opti()
    X = opti.variable(nx, P); U = opti.variable(1, P); T = opti.variable()
    h = T / K
    xa = [0.0] * nx; xa[1] = -math.pi
    xb = [0.0] * nx
    opti.subject_to(X[:, 0] == ca.DM(xa)); opti.subject_to(X[:, P - 1] == ca.DM(xb))
    cost = 0
    for k in range(K):
        a, m_, b = 2 * k, 2 * k + 1, 2 * k + 2
        fa, fm, fb = f(X[:, a], U[a]), f(X[:, m_], U[m_]), f(X[:, b], U[b])
        opti.subject_to(X[:, b] - X[:, a] - h / 6 * (fa + 4 * fm + fb) == 0)
        opti.subject_to(X[:, m_] - (X[:, a] + X[:, b]) / 2 - h / 8 * (fa - fb) == 0)
        cost += h / 6 * (U[a] ** 2 + 4 * U[m_] ** 2 + U[b] ** 2)
    opti.minimize(T + R * cost)
    opti.subject_to(opti.bounded(-lim["position"], X[0, :], lim["position"]))
    opti.subject_to(opti.bounded(-lim["velocity"], X[n + 1, :], lim["velocity"]))
    opti.subject_to(opti.bounded(-lim["acceleration"], U, lim["acceleration"]))
    if max_rate > 0:
        for i in range(n):
            opti.subject_to(opti.bounded(-max_rate, X[n + 2 + i, :], max_rate))
    opti.subject_to(opti.bounded(0.2, T, 15.0))
    for j in range(P):  # same smooth guess as the Rust planner (cosine blend, u = 0)
        tau = j / (P - 1); s = 0.5 * (1 - math.cos(math.pi * tau))
        sd = 0.5 * math.pi * math.sin(math.pi * tau) / t0
        opti.set_initial(X[1, j], -math.pi + math.pi * s)
        opti.set_initial(X[n + 2, j], math.pi * sd)
    opti.set_initial(T, t0)
    if init is not None:  # a planner solution on the same grid (2K + 1 points)
        opti.set_initial(X, ca.DM(init["states"]).T)
        opti.set_initial(U, ca.DM(init["inputs"]).T)
        opti.set_initial(T, init["duration"])
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": 3000, "tol": 1e-8})
    t = time.perf_counter()
    try:
        sol = opti.solve(); ok = True
    except RuntimeError:
        sol = opti.debug; ok = False
    dt = time.perf_counter() - t
    st = opti.stats()
    return {"T": float(sol.value(T)), "cost": float(sol.value(opti.f)), "seconds": dt, "iterations": st.get("iter_count"),
            "status": st.get("return_status"), "ok": ok}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default=str(ROOT / "nodes/model/rigs/triple-table2.yaml"))
    ap.add_argument("--R", type=float, default=0.1)
    ap.add_argument("--intervals", type=int, default=30)
    ap.add_argument("--max-rate", type=float, default=20.0)
    ap.add_argument("--guesses", default="2.5")
    ap.add_argument("--homotopy-r", type=float, default=None)
    ap.add_argument("--pendulum", default=str(ROOT / "target/release/pendulum"))
    a = ap.parse_args()
    guesses = [float(g) for g in a.guesses.split(",")]
    r0 = a.R if a.homotopy_r is None else a.homotopy_r
    rig = yaml.safe_load(Path(a.rig).read_text()); n = len(rig["links"])
    frm = "-".join(["down"] * n); to = "-".join(["up"] * n)
    def planner(guess_list):
        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "plan.json"
            t = time.perf_counter()
            subprocess.run([a.pendulum, "plan", "--rig", a.rig, "--from", frm, "--to", to,
                            "--R", str(a.R), "--intervals", str(a.intervals), "--coarse",
                            str(a.intervals), "--homotopy-r", str(max(r0, 1e-12)), "--guesses",
                            guess_list, "--max-rate", str(a.max_rate), "--out", str(out)],
                           check=False, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t
            return json.loads(out.read_text()), wall

    p, rust_wall = planner(a.guesses)
    # the NLP solves alone (as IPOPT's time is), without re-simulation and gains
    rust_s = p.get("nlp_seconds") or rust_wall
    runs = [casadi_solve(rig, a.R, a.intervals, g, a.max_rate) for g in guesses]
    for g, r in zip(guesses, runs):
        print(f"IPOPT from T guess {g} s: {r['status']}, T = {r['T']:.5f} s, "
              f"{r['iterations']} iterations, {r['seconds']:.2f} s")
    ok = [r for r in runs if r["ok"]] or runs
    c = dict(min(ok, key=lambda r: r["cost"]))
    c["seconds"] = sum(r["seconds"] for r in runs)
    c["iterations"] = sum(r["iterations"] or 0 for r in runs)
    print(f"problem: {rig['name']} swing-up, Hermite-Simpson K = {a.intervals}, R = {a.R}, "
          f"|joint rates| <= {a.max_rate if a.max_rate > 0 else 'free'} rad/s, "
          f"T guesses {a.guesses} s, planner homotopy from R = {r0}")
    print(f"{'solver':<22} {'status':<24} {'T [s]':>9} {'iters':>7} {'time [s]':>9}")
    print(f"{'pendulum_planner SQP':<22} {str(p['status']):<24} {p['duration']:>9.5f} {p['total_iterations']:>7} {rust_s:>9.2f}")
    print(f"{'CasADi + IPOPT (best)':<22} {c['status']:<24} {c['T']:>9.5f} {c['iterations']:>7} {c['seconds']:>9.2f}")
    print(f"time ratio planner / IPOPT = {rust_s / c['seconds']:.2f} (NLP solve times; the planner's "
          f"whole run with re-simulation and gains: {rust_wall:.2f} s); |T difference| = "
          f"{abs(p['duration'] - c['T']):.2e} s")
    if len(guesses) > 1:
        # Start by start: the planner from one guess (its homotopy included) against IPOPT
        # from the same guess. Where both reach the same optimum (|dT| < 1e-4 s) the time
        # ratio compares the solvers on the same answer.
        print("start by start (planner single start vs IPOPT, same guess):")
        print(f"{'guess [s]':>9} {'planner T':>10} {'[s]':>7} {'IPOPT T':>10} {'[s]':>7} {'same T':>7} {'ratio':>6}")
        same = []
        for g, r in zip(guesses, runs):
            q, _ = planner(str(g))
            qs = q.get("nlp_seconds") or float("nan")
            st = str(q["status"]).lower() == "converged" and r["ok"] and abs(q["duration"] - r["T"]) < 1e-4
            if st:
                same.append((qs, r["seconds"]))
            print(f"{g:>9} {q['duration']:>10.5f} {qs:>7.2f} {r['T']:>10.5f} {r['seconds']:>7.2f} "
                  f"{'yes' if st else 'no':>7} {qs / r['seconds']:>6.2f}")
        if same:
            ps, ips = sum(x for x, _ in same), sum(y for _, y in same)
            print(f"at the same T ({len(same)} of {len(guesses)} starts): planner {ps:.2f} s, "
                  f"IPOPT {ips:.2f} s, ratio {ps / ips:.2f}")
        else:
            print("at the same T: no start where both reached the same optimum")
    if len(p["states"]) == 2 * a.intervals + 1:
        w = casadi_solve(rig, a.R, a.intervals, p["duration"], a.max_rate, init=p)
        print(f"IPOPT from the planner's solution: {w['status']}, T = {w['T']:.5f} s, "
              f"{w['iterations']} iterations, {w['seconds']:.2f} s; "
              f"|T - planner T| = {abs(w['T'] - p['duration']):.2e} s")


if __name__ == "__main__":
    main()
