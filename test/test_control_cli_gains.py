"""`nao-walk gains` via subprocess, checked against an independent gain computation."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from walk_control.core.preview_control import ControllerParams, design


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "walk_control.cli", "gains", *args],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=60,
    )


def _recursion_gains(N: int, q_e: float) -> dict[str, np.ndarray]:
    """G_I, G_x, G_d from the iterated Riccati recursion; G_e from 4.30 on those gains."""
    dt, w2 = 0.01, 9.8 / 0.26
    A = np.array([[1, dt, 0], [w2 * dt, 1, -w2 * dt], [0, 0, 1]], dtype=float)
    B = np.array([[0], [0], [dt]], dtype=float)
    C = np.array([[0, 0, 1]], dtype=float)
    Aa = np.block([[np.eye(1), C @ A], [np.zeros((3, 1)), A]])
    Ba = np.vstack([C @ B, B])
    Q = np.diag([q_e, 0, 0, 1e-10])
    P = np.eye(4)
    for _ in range(20000):
        S = 1e-10 + (Ba.T @ P @ Ba)[0, 0]
        P_new = Q + Aa.T @ P @ Aa - np.outer(Aa.T @ P @ Ba, Ba.T @ P @ Aa) / S
        done = np.max(np.abs(P_new - P)) <= 1e-12 * np.max(np.abs(P_new))
        P = P_new
        if done:
            break
    S = 1e-10 + (Ba.T @ P @ Ba)[0, 0]
    K = (Ba.T @ P @ Aa)[0] / S
    Ac = Aa - Ba @ K[None, :]
    X = P @ np.array([1.0, 0, 0, 0])
    G_d = []
    for _ in range(N):
        G_d.append(-(Ba[:, 0] @ X) / S)
        X = Ac.T @ X
    G_d = np.array(G_d)
    row = (C @ (A - B * K[0] @ C - B @ K[None, 1:]))[0]
    G_e = np.array([row / (dt * G_d[t0 - 2 :].sum()) for t0 in range(2, N + 2)])
    return {"G_I": K[0], "G_x": K[1:], "G_d": G_d, "G_e": G_e}


def test_gains_json_matches_independent_computation() -> None:
    """JSON keys, shapes and values for --N 60 --q-e 5 match the recursion-based gains."""
    res = _run("--N", "60", "--q-e", "5")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    ref = _recursion_gains(60, 5.0)
    print("G_I", out["G_I"], ref["G_I"], "G_x", out["G_x"], ref["G_x"])
    assert set(out) >= {"G_I", "G_x", "G_d", "L", "G_e"}
    assert isinstance(out["G_I"], float) and len(out["G_x"]) == 3 and len(out["G_d"]) == 60
    assert np.array(out["L"]).shape == (3, 2)
    G_e = np.array(out["G_e"])
    assert G_e.shape == (60, 4) and list(G_e[:, 0]) == list(range(2, 62))
    np.testing.assert_allclose(out["G_I"], ref["G_I"], rtol=1e-6)
    np.testing.assert_allclose(out["G_x"], ref["G_x"], rtol=1e-6)
    np.testing.assert_allclose(out["G_d"], ref["G_d"], rtol=1e-6, atol=1e-6 * 200)
    np.testing.assert_allclose(G_e[:, 1:], ref["G_e"], rtol=1e-5)
    assert out["G_d"][0] == -out["G_I"]
    np.testing.assert_allclose(out["L"], design(ControllerParams()).L, rtol=1e-12)


def test_gains_bad_parameter_exit_code() -> None:
    """A bad override exits with 2 and names the parameter and the rule."""
    res = _run("--dt", "-0.01")
    print(res.stderr.strip())
    assert res.returncode == 2
    assert "dt must be a finite number > 0" in res.stderr
    res = _run("--N", "0")
    print(res.stderr.strip())
    assert res.returncode == 2 and "preview_samples" in res.stderr
