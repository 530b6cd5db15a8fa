"""Wave-variable identities (paper eq. 4–5) and the port equations, as properties.

Impedances: positive scalars (floats for 1 DOF, vectors for n DOF) and random SPD matrices
with a bounded condition number. Each property is checked to 1e-9 relative to the size of
the terms involved.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wavetele.common.waves import Impedance, MatrixImpedance, ScalarImpedance, clip_norm, dot, impedance

FAST = settings(max_examples=150, deadline=None)
REL = 1e-9

b_scalar = st.floats(1e-2, 1e3)
value = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


def spd(n: int, seed: int, scale: float, cond: float) -> np.ndarray:
    """A random SPD matrix with eigenvalues log-spread over [scale, scale·cond]."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    w = scale * cond ** rng.uniform(0.0, 1.0, n)
    m = (q * w) @ q.T
    return 0.5 * (m + m.T)


@st.composite
def matrix_case(draw):
    n = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    scale = draw(st.floats(0.1, 75.0))
    cond = draw(st.floats(1.0, 100.0))
    rng = np.random.default_rng(seed + 1)
    vecs = [rng.normal(size=n) * draw(st.floats(1e-3, 1e2)) for _ in range(4)]
    return MatrixImpedance(spd(n, seed, scale, cond)), vecs


@st.composite
def scalar_case(draw):
    """Scalar b on floats (1 DOF) or on vectors (n DOF, same b everywhere)."""
    b = draw(b_scalar)
    n = draw(st.integers(1, 4))
    if n == 1:
        vals = [draw(value) for _ in range(4)]
        return ScalarImpedance(b), vals
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return ScalarImpedance(b, n), [rng.normal(size=n) * draw(st.floats(1e-3, 1e2)) for _ in range(4)]


any_case = st.one_of(scalar_case(), matrix_case())


def close(a, b, scale: float) -> None:
    np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=REL, atol=REL * max(scale, 1e-300))


def mag(*xs) -> float:
    return max(float(np.max(np.abs(np.asarray(x, dtype=float)))) for x in xs)


@FAST
@given(any_case)
def test_eq5_power_identity(case):
    z, (xdot, force, _, _) = case
    u, v = z.encode(xdot, force)
    lhs = dot(xdot, force)
    rhs = 0.5 * dot(u, u) - 0.5 * dot(v, v)
    scale = 0.5 * dot(u, u) + 0.5 * dot(v, v) + abs(lhs)
    # products of values near 1e-160 are subnormal, where precision is absolute, not relative: a floor of a few
    # smallest normal numbers (hypothesis found such a case: 0 vs 1e-318)
    assert abs(lhs - rhs) <= REL * scale + 16 * np.finfo(float).tiny


@FAST
@given(any_case)
def test_encode_decode_round_trip(case):
    z, (xdot, force, u0, v0) = case
    u, v = z.encode(xdot, force)
    x2, f2 = z.decode(u, v)
    close(x2, xdot, mag(xdot, force, u, v))
    close(f2, force, mag(xdot, force, u, v))
    # and the other way round
    x3, f3 = z.decode(u0, v0)
    u3, v3 = z.encode(x3, f3)
    close(u3, u0, mag(u0, v0, x3, f3))
    close(v3, v0, mag(u0, v0, x3, f3))


@FAST
@given(any_case)
def test_encode_matches_eq4_definition(case):
    """u = (b·ẋ + F)/√(2b), v = (b·ẋ − F)/√(2b) with √(2b) the SPD root (S² = 2b)."""
    z, (xdot, force, _, _) = case
    u, v = z.encode(xdot, force)
    if isinstance(z, MatrixImpedance):
        s = z.s
        close(s @ s, 2 * z.b, mag(z.b))
        close(s @ u, z.b @ xdot + force, mag(z.b @ xdot, force))
        close(s @ v, z.b @ xdot - force, mag(z.b @ xdot, force))
    else:
        r = math.sqrt(2 * z.b)
        close(u, (z.b * np.asarray(xdot) + force) / r, mag(u, v))
        close(v, (z.b * np.asarray(xdot) - force) / r, mag(u, v))


@FAST
@given(any_case)
def test_master_port_consistent_with_eq4(case):
    """(u_m, F_m) = master_port(ẋ_m, v_m) must encode back to (u_m, v_m)."""
    z, (xdot_m, v_m, _, _) = case
    u_m, f_m = z.master_port(xdot_m, v_m)
    u2, v2 = z.encode(xdot_m, f_m)
    scale = mag(u_m, v_m, f_m, xdot_m)
    close(u2, u_m, scale)
    close(v2, v_m, scale)
    # the power delivered into the channel at the master port is ½u_m² − ½v_m² (eq. 5)
    p = dot(xdot_m, f_m)
    # squares of values near 1e-160 are subnormal, where a double's spacing is absolute (5e-324), not relative: the
    # smallest normal double bounds that rounding (hypothesis drew ẋ = 1.2e-160 in CI, 2026-12-23)
    energy = dot(u_m, u_m) + dot(v_m, v_m) + abs(p)
    assert abs(p - (0.5 * dot(u_m, u_m) - 0.5 * dot(v_m, v_m))) <= REL * energy + sys.float_info.min


@FAST
@given(any_case)
def test_slave_port_unmatched_consistent_with_eq4(case):
    z, (u_s, force_s, _, _) = case
    xdot_sd = z.slave_velocity(u_s, force_s, False)
    v_s = z.slave_return(u_s, force_s, False)
    u2, v2 = z.encode(xdot_sd, force_s)
    scale = mag(u_s, v_s, force_s, xdot_sd)
    close(u2, u_s, scale)
    close(v2, v_s, scale)


@FAST
@given(any_case)
def test_slave_port_matched_consistent_with_eq4(case):
    """Matched: the port force is F_s + b·ẋ_sd (virtual damper b in parallel), and v_s = −S⁻¹F_s."""
    z, (u_s, force_s, _, _) = case
    xdot_sd = z.slave_velocity(u_s, force_s, True)
    v_s = z.slave_return(u_s, force_s, True)
    port_force = force_s + z.mul_b(xdot_sd)
    u2, v2 = z.encode(xdot_sd, port_force)
    scale = mag(u_s, v_s, force_s, port_force, xdot_sd)
    close(u2, u_s, scale)
    close(v2, v_s, scale)
    close(v_s, -z.solve_s(force_s), scale)


@FAST
@given(any_case)
def test_matched_free_slave_reflects_nothing_and_follows(case):
    """With F_s = 0 a matched slave returns no wave and moves at the velocity the wave encodes."""
    z, (xdot_m, _, _, _) = case
    zero = 0.0 * xdot_m
    u_m, _ = z.master_port(xdot_m, zero)
    v_s = z.slave_return(u_m, zero, True)
    close(v_s, zero, mag(u_m))
    close(z.slave_velocity(u_m, zero, True), xdot_m, mag(xdot_m, u_m))


def _diag_gains(z, draw_seed: int):
    rng = np.random.default_rng(draw_seed)
    if isinstance(z, ScalarImpedance) and z.dof == 1:
        return float(rng.uniform(0, 500)), float(rng.uniform(0, 100))
    kind = rng.integers(0, 2)
    if kind == 0:  # scalar gains on every DOF
        return float(rng.uniform(0, 500)), float(rng.uniform(0, 100))
    return rng.uniform(0, 500, z.dof), rng.uniform(0, 100, z.dof)


@FAST
@given(any_case, st.integers(0, 2**32 - 1), st.booleans())
def test_pd_solver_solves_the_algebraic_loop(case, seed, matched):
    """F = kp·e + kd·(ẋ_sd − ẋ_s) with ẋ_sd = slave_velocity(u_s, F): plug the solution back."""
    z, (u_s, pos_err, xdot_s, _) = case
    kp, kd = _diag_gains(z, seed)
    force = z.pd_solver(kp, kd, matched)(u_s, pos_err, xdot_s)
    xdot_sd = z.slave_velocity(u_s, force, matched)
    rhs = kp * pos_err + kd * (xdot_sd - xdot_s)
    close(force, rhs, mag(force, kp * pos_err, kd * xdot_sd, kd * xdot_s))


@FAST
@given(b_scalar, value, value, value, value, st.booleans())
def test_scalar_and_1x1_matrix_agree_on_vectors(b, a1, a2, a3, a4, matched):
    s = ScalarImpedance(b)
    m = MatrixImpedance([[b]])
    va = np.array([a1])
    scale = mag(a1, a2, a3, a4) * max(1.0, b, 1 / b)
    for fs, fm in (
        (s.encode(a1, a2), m.encode(va, np.array([a2]))),
        (s.decode(a1, a2), m.decode(va, np.array([a2]))),
        (s.master_port(a1, a2), m.master_port(va, np.array([a2]))),
    ):
        close(fs[0], fm[0][0], scale)
        close(fs[1], fm[1][0], scale)
    close(s.slave_velocity(a1, a2, matched), m.slave_velocity(va, np.array([a2]), matched)[0], scale)
    close(s.slave_return(a1, a2, matched), m.slave_return(va, np.array([a2]), matched)[0], scale)
    fs = s.pd_solver(50.0, 7.0, matched)(a1, a3, a4)
    fm = m.pd_solver(50.0, 7.0, matched)(va, np.array([a3]), np.array([a4]))
    close(fs, fm[0], scale * 60)


@FAST
@given(b_scalar, st.integers(2, 5), st.integers(0, 2**32 - 1), st.booleans())
def test_scalar_b_on_vectors_equals_b_times_identity(b, n, seed, matched):
    rng = np.random.default_rng(seed)
    x, f = rng.normal(size=n), rng.normal(size=n)
    s, m = ScalarImpedance(b, n), MatrixImpedance(b * np.eye(n))
    scale = max(1.0, b, 1 / b) * mag(x, f)
    for a, c in zip(s.encode(x, f), m.encode(x, f), strict=True):
        close(a, c, scale)
    close(s.slave_velocity(x, f, matched), m.slave_velocity(x, f, matched), scale)
    kp, kd = rng.uniform(0, 100, n), rng.uniform(0, 30, n)
    close(s.pd_solver(kp, kd, matched)(x, f, x), m.pd_solver(kp, kd, matched)(x, f, x), scale * 200)


@pytest.mark.parametrize("matched", [False, True])
def test_impedance_factory_1x1_matrix_for_one_dof_works_on_floats(matched):
    """BUG: ``b = [[10.0]]`` with ``dof = 1`` passes scenario validation, but ``impedance`` builds a
    MatrixImpedance while every 1-DOF station value is a float, so the first tick raises in matmul.
    A 1×1 matrix for one DOF must behave exactly like the scalar."""
    z1, zm = impedance(10.0, 1), impedance([[10.0]], 1)
    assert zm.dof == 1
    for a, c in zip(z1.encode(0.3, -0.2), zm.encode(0.3, -0.2), strict=True):
        assert float(np.asarray(c).reshape(-1)[0]) == pytest.approx(a, rel=1e-12)
    fs = z1.pd_solver(100.0, 20.0, matched)(0.4, 0.01, 0.1)
    fm = zm.pd_solver(100.0, 20.0, matched)(0.4, 0.01, 0.1)
    assert float(np.asarray(fm).reshape(-1)[0]) == pytest.approx(fs, rel=1e-12)


@pytest.mark.parametrize(
    "bad",
    [
        [[1.0, 2.0], [2.0, 1.0]],  # indefinite
        [[1.0, 0.5], [0.4, 1.0]],  # not symmetric
        [[0.0, 0.0], [0.0, 1.0]],  # semi-definite
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],  # not square
        [[float("nan"), 0.0], [0.0, 1.0]],
    ],
)
def test_matrix_impedance_refuses_non_spd(bad):
    with pytest.raises(ValueError):
        MatrixImpedance(bad)


@pytest.mark.parametrize("b", [0.0, -1.0, float("inf"), float("nan")])
def test_scalar_impedance_refuses_non_positive(b):
    with pytest.raises(ValueError):
        ScalarImpedance(b)


def test_impedance_factory_checks_matrix_size():
    with pytest.raises(ValueError, match="DOF"):
        impedance(np.eye(3), 2)


@FAST
@given(st.floats(-1e6, 1e6), st.floats(0, 1e3))
def test_clip_norm_bounds_floats(x, limit):
    y = clip_norm(x, limit)
    assert abs(y) <= limit
    if abs(x) <= limit:
        assert y == x


def test_clip_norm_bounds_vectors_per_component():
    y = clip_norm(np.array([3.0, -0.5, -7.0]), 1.0)
    np.testing.assert_array_equal(y, [1.0, -0.5, -1.0])


def test_clip_norm_returns_a_vector_within_its_limits_itself_and_a_new_one_when_it_clips():
    """The slave port tests ``is`` to know whether its velocity was clipped."""
    x = np.array([0.5, -1.0, 1.0])
    assert clip_norm(x, 1.0) is x
    y = clip_norm(np.array([0.5, -1.5, 0.0]), 1.0)
    np.testing.assert_array_equal(y, [0.5, -1.0, 0.0])
    z = clip_norm(np.array([0.5, math.nan]), 1.0)  # NaN is not clipped away (as np.clip keeps it)
    assert math.isnan(z[1]) and z[0] == 0.5


@FAST
@given(st.floats(1e-3, 1e3), st.integers(2, 9), st.integers(0, 2**32 - 1), st.booleans())
def test_scalar_b_vector_path_gives_the_float_path_bit_for_bit_per_joint(b, n, seed, matched):
    """The n-DOF factors (vectors of b, √(2b), ½b⁻¹, 2S⁻¹, the PD gains) multiply to exactly the floats' products,
    and the fused ½b⁻¹, 2S⁻¹ give exactly the generic forms' two multiplications (scaling by two is exact)."""
    rng = np.random.default_rng(seed)
    u, f, xd, e, v = (rng.normal(size=n) for _ in range(5))
    zn, z1 = ScalarImpedance(b, n), ScalarImpedance(b, 1)
    solve_n, solve_1 = zn.pd_solver(100.0, 20.0, matched), z1.pd_solver(100.0, 20.0, matched)
    got = (zn.master_port(xd, v), zn.slave_velocity(u, f, matched), zn.slave_return(u, f, matched), solve_n(u, e, xd))
    for i in range(n):
        want = (
            z1.master_port(float(xd[i]), float(v[i])),
            z1.slave_velocity(float(u[i]), float(f[i]), matched),
            z1.slave_return(float(u[i]), float(f[i]), matched),
            solve_1(float(u[i]), float(e[i]), float(xd[i])),
        )
        assert got[0][0][i] == want[0][0] and got[0][1][i] == want[0][1]
        assert (got[1][i], got[2][i], got[3][i]) == want[1:]
        ui, fi = float(u[i]), float(f[i])
        assert want[1] == Impedance.slave_velocity(z1, ui, fi, matched)
        assert want[2] == Impedance.slave_return(z1, ui, fi, matched)
