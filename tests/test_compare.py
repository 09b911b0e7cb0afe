"""The MPC baseline (onepedal.mpc) and the league table (onepedal compare).

Named checks: the MPC keeps its constraints on every row (torque range, request rate, friction within the
1 % the bound holds to), tracks as well as the laws it is compared with, times its solves, refuses bad
tuning; the league table's verdicts follow from its rows with the stated margin; every front end writes
the same table; the figures show the data.
"""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import onepedal
from onepedal.cli import main
from onepedal.compare import MARGIN, MU_TOL, _verdict, compare, respects_friction, tracking_scenarios, tuned_gains
from onepedal.stages import resolve_key

SHORT = {"sim.t_end": 45.0}  # the paper maneuver up to its friction-limited acceleration on the grade


@pytest.fixture(scope="module")
def mpc_speed():
    from onepedal.mpc import MPC

    sc = onepedal.load_scenario("paper-speed", overrides=SHORT)
    ctl = MPC(sc)
    return sc, ctl, onepedal.simulate(sc, controller=ctl)


def test_mpc_keeps_its_constraints_on_every_row(mpc_speed):
    sc, ctl, r = mpc_speed
    tr, m = r.trace, r.metrics
    assert r.ok and r.controller == "python:MPC"
    T = tr["torque_request"]
    assert np.all(T <= sc.powertrain.torque_max + 1e-9) and np.all(T >= sc.powertrain.torque_min - 1e-9)
    rate = np.abs(np.diff(tr["torque_request_raw"])) / sc.controller.sample_time
    assert np.max(rate[1:]) <= ctl.tuning["rate_max"] * (1 + 1e-3) + 1.0  # OSQP's accuracy
    assert m["peak_mu_front"] <= (1 + MU_TOL) * sc.controller.mu_usable
    assert m["time_past_peak_slip"] == 0.0
    # the friction is what limits the acceleration on the grade: the MPC uses it, as FCTS does
    assert m["peak_mu_front"] > 0.98 * sc.controller.mu_usable


def test_mpc_tracks_as_well_as_fcts_where_both_meet_the_friction(mpc_speed):
    sc, _, r = mpc_speed
    f = onepedal.simulate(sc, trace=False).metrics
    assert abs(r.metrics["tracking_error_integral"] / f["tracking_error_integral"] - 1.0) < 0.05


def test_mpc_times_every_solve(mpc_speed):
    sc, ctl, _ = mpc_speed
    st = ctl.solve_time_stats()
    assert st["n"] == int(round(sc.sim.t_end / sc.controller.sample_time)) + 1
    assert 0.0 < st["median"] <= st["p99"] <= st["max"]
    assert sum(ctl.status_counts.values()) == st["n"]
    assert ctl.status_counts.get("solved", 0) > 0.9 * st["n"]


def test_mpc_position_mode_tracks_the_position():
    """Position mode on the paper's position maneuver, shortened: the error stays bounded and below FC's."""
    o = {"sim.t_end": 40.0}
    r = onepedal.simulate("paper-position", controller="mpc", overrides=o)
    fc = onepedal.simulate("paper-position", controller="fc", overrides=o, trace=False)
    assert r.ok and r.controller == "mpc"
    assert r.metrics["max_abs_error"] < fc.metrics["max_abs_error"]
    assert np.all(np.isfinite(r.trace["torque_request"]))


@pytest.mark.parametrize("kw, needle", [({"horizon": 0.0}, "horizon"), ({"q": float("nan")}, "q ="),
                                        ({"rate_max": -1.0}, "[1, 1e+07]"), ({"bogus": 1.0}, "unknown MPC setting")])
def test_mpc_bad_tuning_names_the_setting_and_the_range(kw, needle):
    from onepedal.mpc import MPC

    with pytest.raises(ValueError) as exc:
        MPC("paper-speed", **kw)
    assert needle in str(exc.value)


def _row(c, e, mu=0.3, past=0.0, status="ok"):
    # a run above mu_usable 0.45 by more than the tolerance spends time above it
    above = max(1.0 if mu > 0.45 * (1 + MU_TOL) else 0.0, past)
    return {"scenario": "s", "controller": c, "status": status, "tracking_error_integral": e,
            "peak_mu_front": mu, "time_past_peak_slip": past,
            "respects_friction": respects_friction({"time_above_mu_usable": above})}


def test_respects_friction_is_the_one_tolerance_of_the_metrics():
    """The league's test reads the metrics that count what is above (1 + MU_TOL) mu_usable: FCTS at its bound
    on paper-speed (peak 0.4502 of 0.45, within the tolerance) respects it; FC (the wheel spins) does not."""
    assert MU_TOL == onepedal._core.MU_TOL == 0.01
    a = onepedal.simulate("paper-speed", trace=False).metrics
    assert a["peak_mu_front"] > 0.45 and a["time_above_mu_usable"] <= 0.1 and respects_friction(a)
    b = onepedal.simulate("paper-speed", controller="fc", trace=False).metrics
    assert b["time_past_peak_slip"] > 1.0 and not respects_friction(b)  # past the peak, |mu_f| falls
    # the time an unforeseen friction drop takes to show is allowed, no more
    assert respects_friction({"time_above_mu_usable": 0.3}) and not respects_friction({"time_above_mu_usable": 0.31})



def test_verdicts_follow_from_the_rows_with_the_margin():
    # a tie within MARGIN
    v = _verdict([_row("fcts", 100.0), _row("pid", 100.0 * (1 + 0.5 * MARGIN))])
    assert v["outcome"] == "tie"
    # a win beyond it, a loss beyond it
    assert _verdict([_row("fcts", 90.0), _row("pid", 100.0)])["outcome"] == "win"
    v = _verdict([_row("fcts", 110.0), _row("pid", 100.0), _row("fc", 105.0)])
    assert v["outcome"] == "loss" and v["best"] == "pid" and "1.1 times" in v["sentence"]
    # a baseline that tracks better by breaking the friction is not ranked, and is named
    v = _verdict([_row("fcts", 110.0), _row("pid", 50.0, mu=0.5), _row("fc", 120.0)])
    assert v["outcome"] == "win" and v["best"] == "fc" and "pid" in v["sentence"]
    v = _verdict([_row("fcts", 110.0), _row("smc", 80.0, past=0.5)])
    assert v["outcome"] == "only" and "only controller" in v["sentence"]
    # FCTS itself past the friction: no verdict
    assert _verdict([_row("fcts", 10.0, mu=0.6), _row("pid", 100.0)])["outcome"] == "none"


@pytest.fixture(scope="module")
def league(tmp_path_factory):
    out = tmp_path_factory.mktemp("league")
    res = compare(["wind-gusts", "hill-start-hold"], ["fcts", "fc", "pid"], progress=False)
    res.write(out)
    return res, out


def test_league_table_has_every_run_and_the_files(league):
    res, out = league
    assert len(res.rows) == 6
    with open(out / "league.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["scenario"], r["controller"]) for r in rows] == [(r["scenario"], r["controller"]) for r in res.rows]
    for r, w in zip(rows, res.rows):  # the csv has the runs' numbers
        assert float(r["tracking_error_integral"]) == pytest.approx(w["tracking_error_integral"], rel=1e-12)
        # and they are simulate()'s with the tuned gains
        one = onepedal.simulate(w["scenario"], controller=w["controller"], trace=False,
                                overrides=tuned_gains().get(w["controller"], {})).metrics
        assert w["tracking_error_integral"] == one["tracking_error_integral"]
    md = (out / "league.md").read_text()
    assert md.count("\n| wind-gusts |") == 3 and "wins" in md
    assert "<table>" in (out / "league.html").read_text()


def test_league_verdicts_are_the_rows_verdicts(league):
    res, _ = league
    for s, rows in res.by_scenario().items():
        ok = [r for r in rows if r["status"] == "ok" and r["respects_friction"]]
        fc = next(r for r in rows if r["controller"] == "fcts")
        base = sorted((r for r in ok if r["controller"] != "fcts"), key=lambda r: r["tracking_error_integral"])
        if not fc["respects_friction"]:
            assert res.verdicts[s]["outcome"] == "none"
            continue
        if not base:
            assert res.verdicts[s]["outcome"] == "only"
            continue
        rel = fc["tracking_error_integral"] / base[0]["tracking_error_integral"] - 1.0
        want = "tie" if abs(rel) < MARGIN else ("win" if rel < 0 else "loss")
        assert res.verdicts[s]["outcome"] == want


def test_league_figures_show_the_data(league):
    """A figure per scenario with one line per controller, drawn from the traces (not an empty frame)."""
    import matplotlib.image as mpimg

    res, out = league
    for s in ("wind-gusts", "hill-start-hold"):
        png = out / "figures" / f"{s}.png"
        img = mpimg.imread(png)
        assert img.shape[0] > 300 and img.shape[1] > 500
        # coloured pixels: the lines (an empty frame is white, grey and black)
        rgb = img[..., :3]
        colour = (np.max(rgb, axis=2) - np.min(rgb, axis=2)) > 0.3
        assert np.count_nonzero(colour) > 2000
        tr = res.traces[s]
        assert set(tr) == {"fcts", "fc", "pid"} and all(len(v["t"]) > 100 for v in tr.values())


def test_compare_cli_writes_the_table_and_refuses_bad_controllers(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["compare", "hill-start-hold", "--controllers", "fcts,smc", "--out", str(out), "--no-figures",
                 "--quiet"]) == 0
    assert (out / "league.csv").exists() and not (out / "figures").exists()
    assert main(["compare", "hill-start-hold", "--controllers", "fcts,nope", "--out", str(out)]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["compare", "hill-start-hold", "--controllers", "fcts,raw", "--out", str(out)]) == 2


def test_tracking_scenarios_are_the_built_ins_with_a_reference():
    names = tracking_scenarios()
    assert "paper-speed" in names and "paper-position" in names
    assert "liftoff-ice" not in names and "hill-hold-pedal" not in names and "rwd-liftoff-ice" not in names
    assert "rwd-accel-ice" in names and "awd-accel-ice" in names  # rear- and all-wheel-driven cars track too
    assert "curve-liftoff-ice" not in names and "curve-lap" in names
    assert len(names) == len(onepedal.list_scenarios()) - 4  # the four driven by a pedal


def test_the_tuned_gains_meet_the_procedures_constraints_on_the_training_set():
    """tools/tune_baselines.py's choice, re-checked: every tuned baseline finishes every training scenario
    within the friction (peak |mu_f| <= 1.01 mu_usable, no time past the peak slip); the schema's pid and smc
    defaults are the tuned gains; FC keeps the paper study's (docs/paper-notes.md 7)."""
    import json
    from importlib import resources

    d = json.loads(resources.files("onepedal").joinpath("data/tuned_baselines.json").read_text())
    g = d["gains"]
    assert g["pid-tc"] == g["pid"]
    for c in ("fc", "pid", "pid-tc", "smc"):
        for lab, (s, o) in d["train"].items():
            r = onepedal.simulate(s, controller=c, overrides={**o, **g[c]}, trace=False)
            m = r.metrics
            assert r.ok and m["peak_mu_front"] <= (1 + d["mu_tol"]) * r.scenario.controller.mu_usable, (c, lab)
            assert m["time_past_peak_slip"] == 0.0, (c, lab)
    sc = onepedal.load_scenario("paper-speed")
    for k, v in {**g["pid"], **g["smc"]}.items():
        assert resolve_key(sc, k) == pytest.approx(v, rel=1e-4), k


def test_report_league_section_says_what_its_numbers_say(league):
    """The report's section: every verdict sentence is the league's; the MPC's solve time is 'within' the
    10 ms tick only when its 99th percentile is below it."""
    from onepedal.report.rules import fmt
    from onepedal.report.league import league_blocks, league_rows

    res, _ = league
    rows = league_rows(res)
    text = " ".join(b[1] for b in league_blocks(rows, fmt) if b[0] == "p")
    for s, v in res.verdicts.items():
        assert v["sentence"] in text
    table = next(b for b in league_blocks(rows, fmt) if b[0] == "table")
    assert len(table[2]) == len(res.rows)
    for p99, word in ((0.004, "within"), (0.02, "beyond")):
        mpc = dict(res.rows[0], controller="mpc", solve_median_s=0.001, solve_p99_s=p99, solve_max_s=0.03)
        t = " ".join(b[1] for b in league_blocks({**rows, "rows": rows["rows"] + [mpc]}, fmt) if b[0] == "p")
        assert f"({word} the 10 ms tick)" in t


def test_a_batch_refuses_the_mpc_with_the_reason():
    with pytest.raises(TypeError, match="Python controller protocol"):
        onepedal.simulate_batch("paper-speed", {"tire.D": [0.5, 0.6]}, controller="mpc")


@pytest.mark.parametrize("scenario", ["paper-position", "cycle-us06", "brake-wet-motor"])
@pytest.mark.parametrize("dt", [0.001, 0.02])
def test_fcts_holds_its_bound_within_the_tolerance_at_every_tick(scenario, dt):
    """The tolerance's derivation: with ideal sensing FCTS's peak abs(mu_f) is within (1 + MU_TOL) of its
    mu_usable at the documented ticks (measured at most 0.24 %, brake-wet-motor: the brakes' lag), and the
    metric counts no time beyond it."""
    o = {"controller.sample_time": dt}
    if scenario == "cycle-us06":
        o["sim.t_end"] = 300.0
    r = onepedal.simulate(scenario, overrides=o, trace=False)
    m, mu_u = r.metrics, r.scenario.controller.mu_usable
    assert r.ok and m["peak_mu_front"] <= (1 + 0.5 * MU_TOL) * mu_u and m["time_above_mu_usable"] == 0.0


@pytest.mark.parametrize("law", ["fc", "pid", "pid-tc", "smc"])
@pytest.mark.parametrize("scenario", ["paper-speed", "paper-position", "brake-wet-motor"])
def test_every_law_with_the_limit_holds_the_capacity_both_ways(law, scenario):
    """controller.friction_limit = "capacity": the law's front command never beyond its bound Fx_max, driving and
    braking (invariant law_bound, with the tolerance's tire force: at most 0.3 s beyond the usable region), on
    the paper's maneuvers (the front alone brakes: no rear brakes) and with the rear's brakes."""
    from onepedal.invariants import check

    r = onepedal.simulate(scenario, controller=law, overrides={"controller.friction_limit": "capacity"})
    rep = check(r)
    assert r.ok and rep.ok and "law_bound" in rep.checked, rep
    tr = r.trace
    assert np.min(tr["Fx_f_cmd"]) >= -np.max(tr["Fx_max"]) * (1 + 1e-9)  # braking held too
    assert respects_friction(r.metrics)
