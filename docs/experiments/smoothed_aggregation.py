"""Plain against smoothed aggregation on the IRL loop's visitation systems (pyamg).

The experiment behind smoothed aggregation in docs/performance-log.md (the change that
landed, and "Tried and dropped").

    python3 -m venv venv && venv/bin/pip install numpy scipy pyamg   # pyamg 5.4.1 here
    target/release/apprentice gridworld --seed 1 --out grid.json        # 128 x 128
    venv/bin/python docs/experiments/smoothed_aggregation.py grid.json 8 0,1,5,9
    target/release/apprentice gridworld --seed 1 --size 512 --sparse-features --out grid512.json
    venv/bin/python docs/experiments/smoothed_aggregation.py grid512.json 3 0,1,4

It runs the projection loop of `cargo xtask bench --vs-python`'s reference (value
iteration, here to a tighter 1e-6 (1 - gamma) / gamma span, and `mu` by `splu`) for the
given number of iterations, keeping the policies: index 0 is the expert's, 1 the random
pi^(0), 2.. the loop's. For the chosen indices it solves the visitation system
`(I - gamma P_pi^T) d = D` from zero to a relative 2-norm residual of 1e-10 with pyamg's
flexible GMRES (no restart), preconditioned by one V- or W-cycle of plain or smoothed
aggregation (Petrov-Galerkin: symmetry='nonsymmetric'; the prolongation smoothed by one
damped Jacobi step with each row weighted by 1 / its absolute row sum), with one
symmetric Gauss-Seidel sweep before and after on each level, and prints the iterations.
"""
import json
import sys

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

path, iterations, which = sys.argv[1], int(sys.argv[2]), [int(x) for x in sys.argv[3].split(",")]
with open(path) as f:
    data = json.load(f)
S, A, gamma = data["states"], data["actions"], data["discount"]
D = np.asarray(data["initial"], dtype=float)
tr = np.asarray(data["transitions"], dtype=float)
s, a, s2, p = tr[:, 0].astype(np.int64), tr[:, 1].astype(np.int64), tr[:, 2].astype(np.int64), tr[:, 3]
P = [sp.csr_matrix((p[a == k], (s[a == k], s2[a == k])), shape=(S, S)) for k in range(A)]
F = data["features"]
if isinstance(F, dict):  # the sparse form of `apprentice gridworld --sparse-features`
    rows, cols, vals = [], [], []
    for i, row in enumerate(F["rows"]):
        for c, v in row:
            rows.append(i), cols.append(c), vals.append(v)
    phi = sp.csr_matrix((vals, (rows, cols)), shape=(S, F["n_features"]))
else:
    phi = np.asarray(F, dtype=float)
w_true = np.asarray(data["reward_weights"], dtype=float)


def plan(R):
    V = np.zeros(S)
    while True:
        Q = np.stack([R + gamma * (P[k] @ V) for k in range(A)])
        V_new = Q.max(axis=0)
        if np.ptp(V_new - V) < 1e-6 * (1 - gamma) / gamma:
            return Q.argmax(axis=0)
        V = V_new


def visitation_matrix(policy):
    rows = [P[k][policy == k] for k in range(A)]
    order = np.concatenate([np.flatnonzero(policy == k) for k in range(A)])
    P_pi = sp.vstack(rows).tocsr()[np.argsort(order)]
    return (sp.identity(S, format="csr") - gamma * P_pi.T).tocsr()


def mu(policy):
    return phi.T @ spla.splu(visitation_matrix(policy).tocsc()).solve(D)


policies = [plan(phi @ w_true)]
mu_e = mu(policies[0])
policies.append(np.random.default_rng(0).integers(0, A, size=S))
mu_bar = mu(policies[1])
for _ in range(iterations):
    w = mu_e - mu_bar
    policies.append(plan(phi @ (w / np.linalg.norm(w))))
    d = mu(policies[-1]) - mu_bar
    mu_bar = mu_bar + np.clip(d @ (mu_e - mu_bar) / (d @ d), 0.0, 1.0) * d

gs = ("gauss_seidel", {"sweep": "symmetric", "iterations": 1})
# pyamg's default `improve_candidates` relaxes the near-null-space candidates (ones) by
# four symmetric Gauss-Seidel sweeps on `M x = 0` at the finest level before the
# tentative prolongator is fitted to them; `None` keeps them piecewise constant, like
# the aggregation of `mdp_core` (and of docs/experiments/smoothed-aggregation.patch).
local = ("jacobi", {"omega": 1.0, "weighting": "local"})
variants = {
    "plain, constant candidates": dict(smooth=None, improve_candidates=None),
    "smoothed, constant candidates": dict(smooth=local, improve_candidates=None),
    "smoothed, relaxed candidates": dict(smooth=local),
}
for i in which:
    M = visitation_matrix(policies[i])
    for name, options in variants.items():
        ml = pyamg.smoothed_aggregation_solver(
            M, symmetry="nonsymmetric", strength=None, max_coarse=160, presmoother=gs, postsmoother=gs, **options
        )
        for cycle in ("V", "W"):
            residuals = []
            np.random.seed(0)  # the spectral radius estimate starts from a random vector
            ml.solve(D, tol=1e-10, accel="fgmres", cycle=cycle, residuals=residuals, maxiter=200)
            levels = [level.A.shape[0] for level in ml.levels]
            print(f"policy {i} {name:30s} {cycle}-cycle: {len(residuals) - 1:3d} iterations, levels {levels}")
