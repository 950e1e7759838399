"""pressctl sim with hostile recipes and parts (the attack on this wave's press cycle): a part too soft to ever
reach the press force, a part out of reach, a dwell longer than the run; each is NOK, ends safe (decompressed
below 2 kN before the return, valve near null at home) and is stored with --results; a recipe that could never
finish is refused before anything runs."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from presscontrol.cli import main
from presscontrol.cycle.recipe import RETURN_FORCE_MAX_N
from presscontrol.cycle.store import ResultStore

ROOT = Path(__file__).resolve().parents[2]


def _scenario(tmp_path, recipe_edit=None, scenario_edit=None):
    r = yaml.safe_load(open(ROOT / "config/recipes/press-50kN.yaml"))
    r["press_config"] = str(ROOT / "config/press.yaml")
    if recipe_edit:
        recipe_edit(r)
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(r))
    s = yaml.safe_load(open(ROOT / "config/scenarios/press-cycle.yaml"))
    s["press_config"] = r["press_config"]
    s["recipe"] = str(tmp_path / "r.yaml")
    if scenario_edit:
        scenario_edit(s)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(s))
    return tmp_path / "s.yaml"


def _sim(tmp_path, capsys, scn):
    db = tmp_path / "results.sqlite"
    rc = main(["sim", "--scenario", str(scn), "--out", str(tmp_path / "o.csv"), "--results", str(db), "--json"])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if rc == 0 else None), out.err, db


@pytest.mark.parametrize("name,edit,why", [
    ("soft part", lambda s: s["loads"][0].update(stiffness_npm=2e6), "position limit"),   # 50 kN needs 25 mm
    ("part out of reach", lambda s: s["loads"][0].update(onset_m=0.2), "position limit"),
])
def test_a_force_never_reached_ends_nok_decompressed_and_home(tmp_path, capsys, name, edit, why):
    rc, doc, err, db = _sim(tmp_path, capsys, _scenario(tmp_path, scenario_edit=edit))
    assert rc == 0, err
    c = doc["cycle"]
    assert c["result"] == "nok" and why in c["nok_reason"]
    assert [s["name"] for s in c["steps"]][-2:] == ["decompress", "return"]
    assert c["force_at_return_start_n"] < RETURN_FORCE_MAX_N
    data = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True)
    assert abs(data["x1_true_m"][-1] - 0.02) < 5e-4 and abs(data["u_v"][-1]) < 0.05   # home, the valve near null
    with ResultStore(db, readonly=True) as st:
        (part,) = st.parts()
    assert part["result"] == "nok" and why in part["nok_reason"] and part["source"].startswith("sim:")


def test_a_dwell_longer_than_the_run_is_stored_nok(tmp_path, capsys):
    scn = _scenario(tmp_path, lambda r: r["steps"][2].update(dwell_s=1e5), lambda s: s.update(duration_s=5.0))
    rc, doc, err, db = _sim(tmp_path, capsys, scn)
    assert rc == 0, err
    assert doc["cycle"]["result"] == "nok" and doc["cycle"]["steps"][-1]["t_end_s"] is None
    with ResultStore(db, readonly=True) as st:
        assert [p["result"] for p in st.parts()] == ["nok"]


@pytest.mark.parametrize("edit,key", [
    (lambda r: r["steps"][2].update(dwell_s=1e9), "steps[2].dwell_s"),                 # beyond the declared 1e5 s
    (lambda r: r["steps"][1].update(ramp_nps=10.0), "steps[1].ramp_nps"),              # a ramp of 2 hours
    (lambda r: r["steps"].pop(3), "steps[3]"),                                          # return right after the hold
    (lambda r: r["steps"][3].update(to_force_n=30000.0), "steps[3].to_force_n"),       # returns at 30 kN
    (lambda r: r["steps"][3].update(to_force_n=-20000.0), "steps[3].to_force_n"),      # ran the ram up into x = 0
])
def test_a_recipe_that_could_never_finish_or_end_safe_is_refused_before_the_run(tmp_path, capsys, edit, key):
    rc, _, err, db = _sim(tmp_path, capsys, _scenario(tmp_path, edit))
    assert rc == 2 and key in err and not db.exists() and not (tmp_path / "o.csv").exists()


def test_sim_out_never_writes_through_a_symlink(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (tmp_path / "o.csv").symlink_to(victim)
    rc = main(["sim", "--scenario", str(ROOT / "config/scenarios/press-cycle.yaml"), "--duration", "0.01",
               "--out", str(tmp_path / "o.csv")])
    capsys.readouterr()
    assert rc == 2 and victim.read_text() == "precious\n"


# a cap transducer offset of +1 MPa (+5 kN) was taken as contact 2 ms into the approach (fixed: contact needs the
# reference at contact_min_speed_ratio x speed_mps and the condition held for contact_confirm_s)
def test_a_force_offset_is_not_contact_at_standstill(tmp_path, capsys):
    scn = _scenario(tmp_path, scenario_edit=lambda s: s.setdefault("sensors", {}).setdefault("pressure", {})
                    .update(offset_p1_pa=1e6))
    rc, doc, err, _ = _sim(tmp_path, capsys, scn)
    assert rc == 0, err
    approach = doc["cycle"]["steps"][0]
    assert approach["t_end_s"] - approach["t_start_s"] > 0.5  # it moved to the part (about 2 s)
