"""Property tests of the control laws (docs/architecture.md, testing layers).

For any admissible state the FCTS command satisfies |Fx_f_cmd| <= mu_usable*Fz_f,
with the net force F inside and outside the capacity, in both modes; the FC
baseline has no such bound. Inside the capacity the FCTS feedback opposes the
error (speed: Eq. 29 with the stable sign, position: Eq. 38).
"""
import math

import numpy as np
from hypothesis import event, given, note, settings
from hypothesis import strategies as st

from onepedal import _core
from conftest import compiled_dicts

#: The controller stages' dicts as a scenario fills them (field tables of op_fcts.h / op_fc.h)
_CTRL = {k: compiled_dicts(controller=k).loop["controller"] for k in ("fcts", "fc")}
#: Fields the tests read (model, FCTS and FC fields together)
CTRL = {**_CTRL["fc"], **_CTRL["fcts"]}

speeds = st.floats(-40.0, 60.0)
state = st.fixed_dictionaries({
    "x_m": st.floats(-1e4, 1e4), "v_mps": speeds, "omega_f_radps": st.floats(-200.0, 200.0),
    "a_mps2": st.floats(-10.0, 10.0), "grade_rad": st.floats(-0.4, 0.4), "Fa_N": st.floats(-2e3, 5e3),
    "Fx_r_N": st.floats(-3e3, 3e3), "Fz_f_N": st.floats(0.0, 2e4),
    "x_ref_m": st.floats(-1e4, 1e4), "v_ref_mps": speeds, "a_ref_mps2": st.floats(-15.0, 15.0)})


def ctrl(kind, mode, **kw):
    c = dict(_CTRL[kind])
    c.update(mode=0 if mode == "speed" else 1, **kw)
    return c


@settings(max_examples=3000, deadline=None)
@given(inp=state, mode=st.sampled_from(["speed", "position"]), mu=st.floats(0.05, 1.2), r=st.floats(1.01, 20.0))
def test_fcts_force_within_capacity(inp, mode, mu, r):
    out = _core.ctrl_step(ctrl("fcts", mode, mu_usable=mu, r_ratio=r), inp)
    fmax = mu * inp["Fz_f_N"]
    assert math.isclose(out["Fmax_N"], fmax, rel_tol=1e-12, abs_tol=1e-9)
    assert abs(out["Fxf_cmd_N"]) <= fmax * (1 + 1e-12) + 1e-9
    if abs(out["F_N"]) > fmax:  # outside the capacity: the corner case of Eq. 29/38
        assert out["saturated"] == 1
        assert math.isclose(out["Fxf_cmd_N"], math.copysign(fmax, out["F_N"]), rel_tol=1e-12)
    else:  # inside: gain = capacity left (speed) or /(r+1) (position)
        assert out["saturated"] == 0
        left = fmax - abs(out["F_N"])
        expect = left if mode == "speed" else left / (r + 1)
        assert math.isclose(out["gain_N"], expect, rel_tol=1e-9, abs_tol=1e-9)


def _feedback_term(mode, inp, r=CTRL["r_ratio"]):
    """The bracket the FCTS gain multiplies: tanh(e) (Eq. 29) or r tanh(e) + tanh(edot) (Eq. 38), scaled errors."""
    ev = inp["v_mps"] - inp["v_ref_mps"]
    if mode == "speed":
        return math.tanh(ev / CTRL["e_scale"])
    ex = inp["x_m"] - inp["x_ref_m"]
    return r * math.tanh(ex / CTRL["e_scale"]) + math.tanh(ev / CTRL["edot_scale_mps"])


def _check_feedback_sign(mode, inp, out, r=CTRL["r_ratio"]):
    """Unsaturated FCTS step: the feedback Fxf_cmd - F is -gain * bracket, so it opposes the error.

    Returns True when the point exercised the sign strictly (nonzero feedback of a resolvable size)."""
    assert out["saturated"] == 0
    F, fxf, gain = out["F_N"], out["Fxf_cmd_N"], out["gain_N"]
    fb = fxf - F
    s = _feedback_term(mode, inp, r)
    ev = inp["v_mps"] - inp["v_ref_mps"]
    ex = inp["x_m"] - inp["x_ref_m"]
    # the law itself: Fxf_cmd = F - gain * bracket (rounding of F - y and of the bracket)
    assert abs(fb + gain * s) <= 1e-12 * (abs(F) + gain * (r + 1.0)) + 1e-12
    # the errors of one sign push the command the other way (F - y rounds monotonically: no slack needed)
    e, edot = (ev, ev) if mode == "speed" else (ex, ev)
    if e > 1e-6 and edot > 1e-6:
        assert fxf <= F
    elif e < -1e-6 and edot < -1e-6:
        assert fxf >= F
    # more strongly: Fxf - F has the sign of -(bracket) whenever the bracket is not a rounding-level cancellation
    if abs(s) > 1e-12 * (r + 1.0):
        assert fb * s <= 0.0
        if gain * abs(s) > 1e-9 * max(1.0, abs(F)):
            assert fb != 0.0 and math.copysign(1.0, fb) == -math.copysign(1.0, s)
            return True
    return False


@st.composite
def near_capacity_state(draw):
    """Small errors and a net force F inside the capacity, so the unsaturated branch is the one drawn."""
    inp = draw(state)
    inp["Fz_f_N"] = draw(st.floats(100.0, 2e4))
    inp["x_ref_m"] = inp["x_m"] - draw(st.floats(-5.0, 5.0))
    inp["v_ref_mps"] = inp["v_mps"] - draw(st.floats(-5.0, 5.0))
    m = CTRL["m_kg"]
    other = -inp["Fx_r_N"] + inp["Fa_N"] + m * CTRL["g_mps2"] * math.sin(inp["grade_rad"])
    q = draw(st.floats(-0.99, 0.99))  # F / F_max
    inp["a_ref_mps2"] = (q * CTRL["mu_usable"] * inp["Fz_f_N"] - other) / m
    return inp


@settings(max_examples=1000, deadline=None)
@given(inp=st.one_of(state, near_capacity_state()), mode=st.sampled_from(["speed", "position"]))
def test_fcts_feedback_sign_is_stabilising(inp, mode):
    """docs/paper-notes.md 1: the feedback opposes the error (Eq. 29 as printed has the unstable sign), both modes.

    Speed: Fxf_cmd - F = -(F_max - |F|) tanh(e); position (Eq. 38): Fxf_cmd - F =
    -(F_max - |F|)/(r+1) (r tanh(e) + tanh(edot)); checked against the sign of the bracket."""
    out = _core.ctrl_step(ctrl("fcts", mode), inp)
    if out["saturated"]:
        event(f"{mode}: saturated")
        return
    note(f"F={out['F_N']!r} gain={out['gain_N']!r} bracket={_feedback_term(mode, inp)!r} "
         f"Fxf-F={out['Fxf_cmd_N'] - out['F_N']!r}")
    strict = _check_feedback_sign(mode, inp, out)
    event(f"{mode}: unsaturated, sign {'exercised' if strict else 'not resolvable'}")


def test_fcts_feedback_sign_grid():
    """Deterministic companion of the property: every point of an e x edot x F x r grid inside the
    capacity, in both modes, has feedback of the stabilising sign, and the grid exercises the sign
    (nonzero feedback, same-sign and opposite-sign errors) at many points."""
    base = dict(omega_f_radps=30.0, a_mps2=0.0, grade_rad=0.0, Fa_N=0.0, Fx_r_N=0.0, Fz_f_N=4000.0,
                x_ref_m=0.0, v_ref_mps=0.0)
    fmax = CTRL["mu_usable"] * 4000.0
    m = CTRL["m_kg"]
    errs = (-50.0, -3.0, -1.0, -0.1, -1e-3, 0.0, 1e-3, 0.1, 1.0, 3.0, 50.0)
    counts = {"speed": 0, "position": 0, "position_same_sign": 0, "position_opposite_sign": 0}
    for r in (1.01, 2.0, 20.0):
        for F in np.linspace(-0.99 * fmax, 0.99 * fmax, 23):
            for e in errs:
                for edot in errs:
                    for mode in ("speed", "position"):
                        if mode == "speed" and e != edot:
                            continue  # one error in speed mode
                        inp = dict(base, x_m=e, v_mps=edot, a_ref_mps2=F / m)
                        out = _core.ctrl_step(ctrl("fcts", mode, r_ratio=r), inp)
                        assert out["saturated"] == 0
                        assert math.isclose(out["F_N"], F, rel_tol=1e-12, abs_tol=1e-9)
                        if _check_feedback_sign(mode, inp, out, r):
                            counts[mode] += 1
                            if mode == "position" and e * edot > 0:
                                counts["position_same_sign"] += 1
                            elif mode == "position" and e * edot < 0:
                                counts["position_opposite_sign"] += 1
    # 3 r x 23 F points, each with: 10 nonzero errors (speed); 120 (e, edot) pairs with a nonzero bracket
    # (position): 50 same-sign, 50 opposite-sign (no r tanh(e) = -tanh(edot) cancellation on this grid), 20 with
    # one error zero
    n = 3 * 23
    assert counts == {"speed": n * 10, "position": n * 120, "position_same_sign": n * 50,
                      "position_opposite_sign": n * 50}, counts


def test_fc_has_no_friction_bound():
    """The FC baseline with fixed gains asks for more than the tire can carry."""
    inp = dict(x_m=0.0, v_mps=10.0, omega_f_radps=35.0, a_mps2=0.0, grade_rad=0.0, Fa_N=50.0, Fx_r_N=-100.0,
               Fz_f_N=5000.0, x_ref_m=50.0, v_ref_mps=20.0, a_ref_mps2=2.5)
    for mode in ("speed", "position"):
        fc = _core.ctrl_step(ctrl("fc", mode), inp)
        fcts = _core.ctrl_step(ctrl("fcts", mode), inp)
        assert abs(fc["Fxf_cmd_N"]) > 0.45 * 5000.0 * 1.5
        assert abs(fcts["Fxf_cmd_N"]) <= 0.45 * 5000.0 + 1e-9


def test_fcts_bound_exhaustive_sweep():
    """opendbc-style sweep over the limits: F from -3 to 3 F_max, e over +-50, both modes."""
    base = dict(x_m=0.0, omega_f_radps=30.0, a_mps2=0.0, grade_rad=0.0, Fa_N=0.0, Fx_r_N=0.0, Fz_f_N=4000.0,
                x_ref_m=0.0, v_ref_mps=0.0)
    fmax = 0.45 * 4000.0
    m = CTRL["m_kg"]
    worst = 0.0
    for mode in ("speed", "position"):
        for F in np.linspace(-3 * fmax, 3 * fmax, 61):
            for e in (-50, -3, -1, -0.1, 0.0, 0.1, 1, 3, 50):
                for edot in (-20, -1, 0.0, 1, 20):
                    inp = dict(base, v_mps=edot if mode == "position" else e, x_m=e, a_ref_mps2=F / m)
                    out = _core.ctrl_step(ctrl("fcts", mode), inp)
                    worst = max(worst, abs(out["Fxf_cmd_N"]) / fmax)
    assert worst <= 1 + 1e-12
    assert worst > 0.999  # the bound is reached, not just respected
