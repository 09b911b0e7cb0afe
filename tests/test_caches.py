"""The two caches behind onepedal.simulate (parsed TOML files, compiled scenarios) never serve stale
content: a file changed on disk, a Scenario changed in place, overrides, a CSV profile rewritten."""
from __future__ import annotations

import os

import numpy as np
import pytest

import onepedal
import onepedal.simulate as _unused  # noqa: F401
import sys

sim_mod = sys.modules["onepedal.simulate"]
from onepedal.scenario import load_scenario, scenario_to_toml


def _write(path, text, bump_ns=0):
    path.write_text(text, encoding="utf-8")
    if bump_ns:  # an edit within the file system's time resolution still changes the size or mtime
        st = path.stat()
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + bump_ns))


def test_an_edited_file_is_read_again(tmp_path):
    p = tmp_path / "s.toml"
    base = scenario_to_toml(load_scenario("paper-speed", {"sim.t_end": 10.0}))
    _write(p, base)
    a = onepedal.simulate(p, trace=False)
    _write(p, base.replace("mass = 1346.0", "mass = 1500.0"), bump_ns=1_000_000)
    b = onepedal.simulate(p, trace=False)
    assert load_scenario(p).vehicle.mass == 1500.0
    assert a.metrics["torque_integral"] != b.metrics["torque_integral"]
    # and back: the first content gives the first numbers again
    _write(p, base, bump_ns=2_000_000)
    assert onepedal.simulate(p, trace=False).metrics == a.metrics


def test_a_scenario_changed_in_place_is_compiled_again():
    sc = load_scenario("paper-speed", {"sim.t_end": 10.0})
    a = onepedal.simulate(sc, trace=False)
    sc.vehicle.mass = 1600.0  # pydantic models are mutable: the cache keys on content, not identity
    b = onepedal.simulate(sc, trace=False)
    assert b.metrics["torque_integral"] != a.metrics["torque_integral"]
    assert b.metrics == onepedal.simulate("paper-speed", overrides={"sim.t_end": 10.0, "vehicle.mass": 1600.0},
                                          trace=False).metrics


def test_overrides_do_not_leak_into_the_parsed_file():
    a = onepedal.simulate("paper-speed", overrides={"vehicle.mass": 1500.0, "sim.t_end": 10.0}, trace=False)
    plain = load_scenario("paper-speed")
    assert plain.vehicle.mass == 1346.0 and plain.sim.t_end == 120.0
    assert a.scenario.vehicle.mass == 1500.0


def test_a_rewritten_csv_profile_is_read_again(tmp_path):
    csv = tmp_path / "grade.csv"
    csv.write_text("t_s,grade_deg\n0,0\n5,0\n6,5\n10,5\n", encoding="utf-8")
    sc = {"name": "csv", "sim": {"t_end": 10.0}, "road": {"grade": {"csv": str(csv)}}}
    a = onepedal.simulate(sc, trace=False)
    csv.write_text("t_s,grade_deg\n0,0\n5,0\n6,-5\n10,-5\n", encoding="utf-8")
    b = onepedal.simulate(sc, trace=False)
    assert a.metrics["torque_integral"] != b.metrics["torque_integral"]


def test_cached_compiled_arrays_are_read_only_and_results_repeat():
    r1 = onepedal.simulate("paper-speed", trace=False)
    r2 = onepedal.simulate("paper-speed", trace=False)
    assert r1.metrics == r2.metrics and r1.warnings == r2.warnings and r1.warnings is not r2.warnings
    hits = [c for c, _ in sim_mod._COMPILED.values()]
    assert hits
    for c in hits:
        for v in c.profiles.values():
            if isinstance(v, np.ndarray):
                with pytest.raises(ValueError):
                    v[0] = 1.0
    assert len(sim_mod._COMPILED) <= sim_mod._COMPILED_MAX
