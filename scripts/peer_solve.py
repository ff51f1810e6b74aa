#!/usr/bin/python3
"""The NumPy/SciPy peer of umbra's per-frame solve (docs/BENCHMARKS.md).

Reads the matrices and frames `umbra report` exports into DIR (manifest.json
says each array's file, dtype, shape and memory order), solves the same
regularised problem the way a researcher would, and writes JSON that the
report merges: timings (ms) and agreement with umbra's solutions (relative
Frobenius differences).

    B  = A^T A + lambda_s s D^T D + lambda_r s I       (s = mean diag A^T A)
    dx = B^-1 A^T dy                                   (differential frames)

Measured, single-threaded when run with OPENBLAS_NUM_THREADS=1 (the report
sets it):
  form_B_ms            A.T @ A in float64 plus the regulariser (once per model)
  cho_factor_ms        scipy.linalg.cho_factor(B)
  researcher_ms_*      per frame: A.T @ dy (float64 arrays), then cho_solve
  cho_solve_ms_median  per frame: cho_solve alone
  lstsq_ms             per frame from scratch: numpy.linalg.lstsq on the stacked
                       system [A; sqrt(l_s s) D; sqrt(l_r s) I] x = [dy; 0; 0]
  nnls_ms              one absolute frame: scipy.optimize.nnls(L^T, L^-1 A^T y)
                       with B = L L^T, the same objective as umbra's ADMM
Usage: peer_solve.py DIR --out DIR/peer.json
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import scipy
import scipy.linalg
import scipy.optimize


def load(directory, manifest, name):
    spec = manifest["arrays"][name]
    path = os.path.join(directory, spec["file"])
    if not os.path.exists(path):
        return None
    data = np.fromfile(path, dtype=np.dtype(spec["dtype"]))
    shape = tuple(spec["shape"])
    if data.size != int(np.prod(shape)):
        raise SystemExit(f"{path}: {data.size} values, manifest.json says shape {shape}")
    return data.reshape(shape, order=spec["order"])


def rel(a, b):
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def ms_since(t0):
    return 1e3 * (time.perf_counter() - t0)


def blas_name():
    """The BLAS/LAPACK libraries this process loaded (numpy 1.24 cannot say which it uses)."""
    libs = set()
    with open("/proc/self/maps") as f:
        for line in f:
            fields = line.split()
            if len(fields) < 6:
                continue
            name = os.path.basename(fields[-1]).lower()
            if name.startswith("lib") and any(k in name for k in ("blas", "lapack", "mkl", "blis")):
                libs.add(os.path.realpath(fields[-1]))
    return ", ".join(sorted(libs)) or "unknown"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", help="the report's peer/ directory (manifest.json and arrays)")
    parser.add_argument("--out", required=True, help="JSON file to write")
    args = parser.parse_args()
    with open(os.path.join(args.dir, "manifest.json")) as f:
        manifest = json.load(f)
    repeats = int(manifest.get("repeats", 5))
    out = {
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "blas": blas_name(),
        "threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
    }

    A = load(args.dir, manifest, "A").astype(np.float64)  # the researcher's float64 arrays
    B = load(args.dir, manifest, "B")
    dy = load(args.dir, manifest, "dy").astype(np.float64)
    dx_exact = load(args.dir, manifest, "dx_exact")
    dx_default = load(args.dir, manifest, "dx_default")
    dx_dense = load(args.dir, manifest, "dx_dense")
    edges = load(args.dir, manifest, "edges")
    m, n = A.shape
    frames = dy.shape[1]
    s, ls, lr = manifest["scale"], manifest["lambda_s"], manifest["lambda_r"]

    # D: one row per neighbour pair (+1, -1), so D^T D is the graph Laplacian.
    D = np.zeros((edges.shape[0], n))
    D[np.arange(edges.shape[0]), edges[:, 0]] = 1.0
    D[np.arange(edges.shape[0]), edges[:, 1]] = -1.0

    t0 = time.perf_counter()
    ata = A.T @ A
    B_peer = ata + (ls * np.mean(np.diag(ata))) * (D.T @ D) + (lr * np.mean(np.diag(ata))) * np.eye(n)
    out["form_B_ms"] = ms_since(t0)
    out["B_rel_diff"] = rel(B_peer, B)

    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        factor = scipy.linalg.cho_factor(B, lower=True)
        best = min(best, ms_since(t0))
    out["cho_factor_ms"] = best

    # The researcher's per-frame solve: A.T @ dy, then cho_solve.
    samples, solve_only = [], []
    X = np.zeros((n, frames))
    for r in range(repeats):
        for j in range(frames):
            t0 = time.perf_counter()
            z = A.T @ dy[:, j]
            x = scipy.linalg.cho_solve(factor, z)
            samples.append(ms_since(t0))
            t1 = time.perf_counter()
            scipy.linalg.cho_solve(factor, z)
            solve_only.append(ms_since(t1))
            if r == 0:
                X[:, j] = x
    out["researcher_ms_median"] = float(np.median(samples))
    out["researcher_ms_p99"] = float(np.percentile(samples, 99, method="inverted_cdf"))
    out["researcher_samples"] = len(samples)
    out["cho_solve_ms_median"] = float(np.median(solve_only))
    out["researcher_vs_exact"] = rel(X, dx_exact)
    out["researcher_vs_default"] = rel(dx_default, X)
    out["researcher_vs_dense"] = rel(dx_dense, X)

    # From scratch per frame: lstsq on the stacked regularised system.
    lstsq_frames = min(int(manifest.get("lstsq_frames", 1)), frames)
    if lstsq_frames > 0:
        times, errors = [], []
        for j in range(lstsq_frames):
            t0 = time.perf_counter()
            stacked = np.vstack([A, np.sqrt(ls * s) * D, np.sqrt(lr * s) * np.eye(n)])
            rhs = np.concatenate([dy[:, j], np.zeros(D.shape[0] + n)])
            x = np.linalg.lstsq(stacked, rhs, rcond=None)[0]
            times.append(ms_since(t0))
            errors.append(rel(x, dx_exact[:, j]))
        out["lstsq_ms"] = float(np.median(times))
        out["lstsq_frames"] = lstsq_frames
        out["lstsq_vs_exact"] = float(max(errors))

    # One absolute frame with x >= 0: min 1/2 x'Bx - b'x = 1/2 ||L^T x - L^-1 b||^2 + const.
    y_abs = load(args.dir, manifest, "y_abs")
    x_admm = load(args.dir, manifest, "x_admm")
    if y_abs is not None and x_admm is not None:
        b = A.T @ y_abs.astype(np.float64)
        t0 = time.perf_counter()
        L = np.tril(factor[0])
        rhs = scipy.linalg.solve_triangular(L, b, lower=True)
        try:
            x_nnls, _ = scipy.optimize.nnls(L.T, rhs, maxiter=50 * n)
            out["nnls_ms"] = ms_since(t0)
            out["nnls_vs_admm"] = rel(x_admm, x_nnls)
            out["nnls_active"] = int(np.count_nonzero(x_nnls == 0))
            out["nnls_error"] = None
        except RuntimeError as e:
            out["nnls_ms"] = ms_since(t0)
            out["nnls_error"] = f"scipy.optimize.nnls failed: {e}"
    with open(args.out + ".tmp", "w") as f:
        json.dump(out, f, indent=1, allow_nan=False, default=float)
    os.replace(args.out + ".tmp", args.out)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
