"""The calibration of docs/calibration.md: the loss, the selection rule, and a tiny grid end to end
(resumed, tabled, the chosen config written)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from swarmwall.config import load_config
from swarmwall.experiments import calibration as cal
from swarmwall.experiments.calibration import Calibration, Candidate, Protocol, score, select

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"
PROTO = Protocol()
TINY = Protocol(steps=40, reps_target=3, reps_other=2, struggle_window=(21, 30), early=10, n_boot=20)


def passing() -> dict:
    """A summary meeting C1..C4, settling inside the band at both timers."""
    return {"settle_t0": 450, "settle_t3": 420, "case1_t0_mixing": 0.05, "case1_t3_mixing": 0.02,
            "case2_t3_mixing": 0.04, "case3_t3_mixing_window": 0.5, "case3_t3_mixing": 0.3,
            "case3_t3_mixing_early": 0.6, "crw_case1_mixing": 0.7, "crw_case3_mixing": 0.75,
            "m10": 0.12, "m20": 0.03, "m30": 0.02}


def test_score_all_hold_and_settling_inside_band_is_zero_loss():
    sc = score(passing(), PROTO)
    assert all(sc[k] for k in cal.CONSTRAINTS)
    assert sc["loss"] == 0.0


@pytest.mark.parametrize("change, broken", [
    ({"case1_t0_mixing": 0.15}, "C1"),                                      # not separated
    ({"case3_t3_mixing_window": 0.1}, "C2"),                                # case 3 separates at once
    ({"case3_t3_mixing": 0.58}, "C2"),                                      # ... or never declines
    ({"crw_case3_mixing": 0.2}, "C3"),                                      # walling mixes more than CRW
    ({"m10": 0.025}, "C4"),                                                 # no spike
    ({"m20": 0.10}, "C4"),                                                  # the rise is above 15 robots
])
def test_each_constraint_fails_alone(change, broken):
    sc = score({**passing(), **change}, PROTO)
    assert [k for k in cal.CONSTRAINTS if not sc[k]] == [broken]
    assert sc["loss"] == pytest.approx(1.0)


def test_settling_distance_is_relative_to_the_band_and_averaged_over_timers():
    sc = score({**passing(), "settle_t0": 950, "settle_t3": 175}, PROTO)
    assert sc["settle_dist"] == pytest.approx((450 / 450 + 225 / 450) / 2)


def test_select_ties_go_to_the_candidate_nearest_today():
    default = Candidate(0.2, 1.0, 0.2)
    rows = [{"candidate": Candidate(1.6, 1.0, 0.2), "loss": 0.00},
            {"candidate": Candidate(0.6, 1.0, 0.2), "loss": 0.04},   # tied, nearer
            {"candidate": Candidate(0.35, 1.0, 0.2), "loss": 0.06}]  # not tied
    assert select(rows, default, 0.05)["candidate"] == Candidate(0.6, 1.0, 0.2)
    assert select(rows, default, 0.01)["candidate"] == Candidate(1.6, 1.0, 0.2)
    assert cal.nearness(Candidate(0.4, 0.5, 0.2), default) == pytest.approx(2 * math.log(2))


def test_the_grid_holds_todays_world_and_ties_safedist_to_r_enc():
    g = cal.grid()
    assert len(g) == 30 and Candidate(0.2, 1.0, 0.2) in g
    base = load_config(PAPER)
    assert Candidate(0.2, 1.0, 0.2).config(base).to_dict() == base.to_dict()
    c = Candidate(0.6, 0.5, 0.4).config(base)
    assert (c.world.speed, c.sensing.r_enc, c.sensing.safe_dist, c.world.crw_sigma) == (0.6, 0.5, 0.75, 0.4)
    assert Candidate(1.0, 1.0, 0.2).budget(base) == pytest.approx(3.0)
    assert all("sensing.uwb_range" not in c.changes(base) for c in g)


def test_the_second_stage_adds_one_radius_and_keeps_the_range_above_safedist():
    base = load_config(PAPER)
    first, both = cal.grid(), cal.grid(cal.STAGES[2])
    new = [c for c in both if c not in first]
    assert len(both) == 40 and set(first) < set(both)
    assert {c.r_enc for c in new} == {2.0} and len(new) == 10
    c = Candidate(0.35, 2.0, 0.2).config(base)
    assert (c.sensing.safe_dist, c.sensing.uwb_range) == (3.0, 3.75)
    third = cal.grid(cal.STAGES[3])
    assert len(third) == 50 and set(both) < set(third)
    assert Candidate(0.35, 2.5, 0.2).config(base).sensing.uwb_range == 4.5
    # a base whose range is already enough keeps it
    assert Candidate(0.35, 2.0, 0.2).config(base.replace(**{"sensing.uwb_range": 5.0})).sensing.uwb_range == 5.0
    text = cal.calibrated_toml(PAPER.read_text(), Candidate(0.35, 2.0, 0.2), base)
    assert "uwb_range = 3.75  # calibrated" in text


def test_tiny_grid_runs_resumes_and_publishes(tmp_path, monkeypatch):
    base = load_config(PAPER)
    cands = [Candidate(0.2, 1.0, 0.2), Candidate(0.6, 1.0, 0.2), Candidate(0.6, 0.5, 0.2)]
    out = tmp_path / "grid"
    run = Calibration(out, base, TINY, cands[:2])
    run.run(log=lambda s: None)
    files = sorted(p.name for p in (out / "candidates").iterdir())
    assert files == sorted(f"{c.id}.json" for c in cands[:2])
    assert sorted(p.name for p in (out / "crw").iterdir()) == ["v0.2_sigma0.2.json", "v0.6_sigma0.2.json"]
    s = run.load(cands[1])
    assert 0 <= s["settle_t0"] <= TINY.steps + 1 and 0.0 <= s["case3_t3_mixing"] <= 1.0
    # faster robots spread further in 40 steps: case 1 coverage is larger
    assert s["case1_t3_coverage"] > run.load(cands[0])["case1_t3_coverage"]

    # a rerun with one more candidate simulates only that one, and reuses its CRW cells
    calls = []
    real = cal.sm_summary
    monkeypatch.setattr(cal, "sm_summary", lambda cfg, proto, log: calls.append(cfg.sensing.r_enc) or
                        real(cfg, proto, log))
    monkeypatch.setattr(cal, "crw_summary", lambda cfg, proto: pytest.fail("CRW cell recomputed"))
    full = Calibration(out, base, TINY, cands)
    full.run(log=lambda s: None)
    assert calls == [0.5]
    # a damaged result is redone
    (out / "candidates" / f"{cands[0].id}.json").write_text("{")
    full.run(log=lambda s: None)
    assert calls == [0.5, 1.0]

    rows, chosen = cal.table_rows(full)
    assert len(rows) == 3 and sum(r["chosen"] for r in rows) == 1
    assert chosen["loss"] <= min(r["loss"] for r in full.rows()) + TINY.tie

    doc = tmp_path / "calibration.md"
    doc.write_text("# x\n<!-- calibration:results:begin -->\nSTALE\n<!-- calibration:results:end -->\ntail\n")
    pub = tmp_path / "pub"
    sel = cal.publish(full, pub, doc, tmp_path / "calibrated.toml", PAPER)
    assert (pub / "calibration_heatmap.png").stat().st_size > 0
    assert len((pub / "calibration.csv").read_text().splitlines()) == 4
    assert json.loads((pub / "calibration_selection.json").read_text())["chosen"] == sel["chosen"]
    text = doc.read_text()
    assert "STALE" not in text and text.endswith("tail\n") and sel["chosen"] in text
    written = load_config(tmp_path / "calibrated.toml")
    chosen_c = next(c for c in cands if c.id == sel["chosen"])
    assert written.to_dict() == chosen_c.config(base).to_dict()
    # another stage's table goes between its own markers, its image named relative to the page
    (tmp_path / "docs").mkdir()
    doc2 = tmp_path / "docs" / "stage2.md"
    doc2.write_text("<!-- calibration:results:begin -->\nKEEP\n<!-- calibration:results:end -->\n"
                    "<!-- calibration:stage2:begin -->\nSTALE\n<!-- calibration:stage2:end -->\n")
    cal.publish(full, pub, doc2, None, None, cal.MARKERS[2])
    text = doc2.read_text()
    assert "KEEP" in text and "STALE" not in text and "](../pub/calibration_heatmap.png)" in text


def test_another_protocol_in_the_same_directory_is_refused(tmp_path):
    base = load_config(PAPER)
    Calibration(tmp_path, base, TINY, [])._check_dir()
    with pytest.raises(cal.CalibrationError, match="another protocol"):
        Calibration(tmp_path, base, Protocol(steps=41), []).run()
    with pytest.raises(cal.CalibrationError, match="another protocol"):
        cal.publish(Calibration(tmp_path, base), tmp_path / "pub", None, None, None)
    assert cal.main(["table", "--out", str(tmp_path / "empty"), "--config", str(PAPER)]) == 2


# --- the oracle bound (experiments/oracle.py) ---------------------------------------------------

def _oracle_world(*sets):
    from swarmwall.world.params import kernel_params

    return kernel_params(load_config(PAPER, ["world.speed=0.2", *sets]))


def _step(p, pos, swarm, n, clear=0.4):
    import numpy as np

    from swarmwall.experiments.oracle import oracle_step

    pos = np.asarray(pos, float)[None].copy()
    heading = np.zeros(pos.shape[:2])
    vel = np.zeros(pos.shape)
    swarm = np.asarray(swarm, np.int8)
    track = []
    for _ in range(n):
        oracle_step(pos, heading, vel, swarm, p, clear)
        track.append(pos[0].copy())
    return np.array(track)


def test_oracle_robot_retreats_at_full_speed_and_stops_inside_its_half():
    import numpy as np

    p = _oracle_world()
    track = _step(p, [[8.0, 3.0], [2.0, 7.0], [1.0, 5.0]], [0, 1, 0], 300)
    step = p.speed * p.dt
    # A from x 8 moves left one full step a step until it is 0.4 m inside the left half
    assert track[0, 0, 0] == pytest.approx(8.0 - step)
    x = track[:, 0, 0]
    stop = int(np.argmax(x <= 4.6))
    assert 4.6 - step - 1e-9 <= x[stop] <= 4.6 and (x[stop:] == x[stop]).all()
    assert np.allclose(np.diff(x[:stop + 1]), -step)
    assert 5.4 <= track[-1, 1, 0] <= 5.4 + step + 1e-9
    # a robot already deep in its own half never moves; y never changes without contacts
    assert (track[:, 2] == [1.0, 5.0]).all() and (track[:, :2, 1] == [3.0, 7.0]).all()


def test_oracle_head_on_robots_push_past_each_other_without_overlap():
    import numpy as np

    p = _oracle_world()
    track = _step(p, [[6.0, 5.0], [4.0, 5.05]], [0, 1], 400)
    gap = np.linalg.norm(track[:, 0] - track[:, 1], axis=1)
    assert gap.min() >= 2 * p.radius - 1e-9
    assert track[-1, 0, 0] <= 4.6 + 1e-9 and track[-1, 1, 0] >= 5.4 - 1e-9


def test_oracle_unmixes_a_uniform_start_exactly_when_the_budget_allows():
    from swarmwall.experiments.oracle import budget, oracle_curves

    small = ["world.robots_a=10", "world.robots_b=10"]
    fast = load_config(PAPER, small)                       # 0.6 arena widths in 300 steps
    slow = load_config(PAPER, [*small, "world.speed=0.05"])  # 0.15 widths: far robots cannot cross
    assert budget(fast) == pytest.approx(0.6) and budget(slow) == pytest.approx(0.15)
    f, s = oracle_curves(fast, 3), oracle_curves(slow, 3)
    assert (f["mixing"][:, 0] == s["mixing"][:, 0]).all() and (f["mixing"][:, 0] > 0.2).all()
    assert (f["mixing"][:, 300] == 0).all() and (s["mixing"][:, 300] > 0).all()
    assert f["mixing"][:, 1:].mean() < s["mixing"][:, 1:].mean()
    # the neighbour measure rises as the swarms part
    assert (f["knn_same"][:, 300] > f["knn_same"][:, 0]).all()


def test_oracle_figure_redraws_from_stored_rows_and_refuses_a_bad_point(tmp_path):
    from swarmwall.experiments import oracle

    rows = [{"speed_m_s": v, "arena_widths": 3 * v, "who": who, "reduction_at_end": r, "reduction_mean": r / 2}
            for v in (0.2, 0.6) for who, r in (("oracle", 1.0), ("potential", 0.2), ("sm", 0.0))]
    (tmp_path / "oracle_bound.json").write_text(json.dumps({"rows": rows}))
    common = ["--out", str(tmp_path), "--config", str(PAPER), "--redraw", "--mark", "today=0.2"]
    assert oracle.main([*common, "--point", "RL;mean;0.2;0.05"]) == 0
    assert (tmp_path / "oracle_bound.png").stat().st_size > 0
    assert oracle.main([*common, "--point", "RL;median;0.2;0.05"]) == 2
    assert oracle.main(["--out", str(tmp_path / "none"), "--config", str(PAPER), "--redraw"]) == 2
