"""Floor-plan validation and the plan.toml format (avoid.multipath.plan)."""

import math
import textwrap
import tomllib

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.multipath import plan as plan_module
from avoid.multipath.images import Wall
from avoid.multipath.plan import (
    Plan,
    PlanError,
    estimate_bytes,
    load_plan,
    plan_from_dict,
    plan_to_dict,
    plan_to_toml,
    t_junction_plan,
)


def _base(**extra):
    """A valid minimal plan dict: one wall north of the radar, a 2 m x 2 m area."""
    d = {
        "radar": {"position_m": [0.0, 0.0]},
        "area": {"min_m": [1.0, -1.0], "max_m": [3.0, 1.0], "step_m": 0.5},
        "walls": [{"start_m": [-5.0, 2.0], "end_m": [5.0, 2.0], "name": "north"}],
    }
    for k, v in extra.items():
        d[k] = v
    return d


def _with_walls(*walls):
    return _base(walls=[{"start_m": list(a), "end_m": list(b)} for a, b in walls])


class TestValid:
    def test_basic(self):
        p = plan_from_dict(_base())
        assert isinstance(p, Plan)
        assert p.shape == (4, 4)
        assert p.step_m == 0.5 and p.reflection_loss_db == 3.0 and p.max_bounces == 2
        assert p.walls == (Wall((-5.0, 2.0), (5.0, 2.0), "north"),)
        centres = p.cell_centres_m()
        np.testing.assert_allclose(centres[0], [1.25, -0.75])
        np.testing.assert_allclose(centres[5], [1.75, -0.25])  # iy = 1, ix = 1
        assert p.cell_of((1.8, -0.3)) == 5

    def test_defaults_and_units(self):
        p = plan_from_dict(_base(radar={"position_m": [0, 0], "yaw_deg": 90, "fov_deg": 120}))
        assert p.radar_yaw_rad == pytest.approx(math.pi / 2)
        assert p.fov_rad == pytest.approx(2 * math.pi / 3)
        d = _base()
        del d["area"]["step_m"]
        d["area"]["max_m"] = [11.0, 9.0]
        assert plan_from_dict(d).step_m == 0.25  # the paper's 0.25 m cells

    def test_shared_endpoints_and_t_junction_ok(self):
        # two walls meeting at a corner share an end point: allowed
        plan_from_dict(_with_walls(((-5, 2), (5, 2)), ((5, 2), (5, -5))))
        # collinear walls touching end to end: allowed
        plan_from_dict(_with_walls(((-5, 2), (0, 2)), ((0, 2), (5, 2))))
        p = t_junction_plan()
        assert p.shape == (40, 40) and len(p.walls) == 8

    def test_no_walls(self):
        assert plan_from_dict(_base(walls=[])).walls == ()

    def test_is_input_error(self):
        assert issubclass(PlanError, InputError)


class TestRaises:
    @pytest.mark.parametrize(
        "walls, match",
        [
            ((((-5, 2), (5, 2)), ((0, 5), (0, 1))), r"walls\[0\] and walls\[1\] cross at \(0, 2\)"),
            ((((-5, 2), (5, 2)), ((0, 2), (0, 5))), r"touch at \(0, 2\).*split the wall"),
            ((((-5, 2), (5, 2)), ((3, 2), (8, 2))), r"overlap along 2 m \(collinear\)"),
        ],
    )
    def test_crossing_walls(self, walls, match):
        with pytest.raises(PlanError, match=match):
            plan_from_dict(_with_walls(*walls))

    def test_zero_length_wall(self):
        with pytest.raises(PlanError, match=r"walls\[1\] has zero length"):
            plan_from_dict(_with_walls(((-5, 2), (5, 2)), ((1, 3), (1, 3))))

    @pytest.mark.parametrize("pos", [[0.0, 2.0], [5.0, 2.0], [0.0, 2.0005]])
    def test_radar_on_wall(self, pos):
        with pytest.raises(PlanError, match=r"the radar at .* is on walls\[0\] 'north'"):
            plan_from_dict(_base(radar={"position_m": pos}))

    @pytest.mark.parametrize(
        "mutate, match",
        [
            (lambda d: d.update(colour="red"), r"unknown key\(s\) in plan: colour"),
            (lambda d: d["radar"].update(height_m=1), r"unknown key\(s\) in radar: height_m"),
            (lambda d: d["walls"][0].update(thickness=0.2), r"walls\[0\]: thickness"),
            (lambda d: d.update(extras={}), r"unknown key\(s\) in plan: extras"),
        ],
    )
    def test_unknown_keys(self, mutate, match):
        d = _base()
        mutate(d)
        with pytest.raises(PlanError, match=match):
            plan_from_dict(d)

    @pytest.mark.parametrize(
        "mutate, match",
        [
            (lambda d: d["area"].update(step_m="0.5"), r"area.step_m must be a number, got str"),
            (lambda d: d["area"].update(step_m=True), r"area.step_m must be a number, got bool"),
            (lambda d: d["radar"].update(position_m=[0, 0, 1]), r"radar.position_m must be a list"),
            (lambda d: d["radar"].update(position_m=[0, "a"]), r"radar.position_m\[1\] must be a"),
            (lambda d: d.update(propagation={"max_bounces": 2.0}), r"max_bounces must be an int"),
            (lambda d: d.update(name=3), r"name must be a string"),
            (lambda d: d.update(walls={"start_m": [0, 0]}), r"walls must be an array of tables"),
            (lambda d: d.update(radar=[1, 2]), r"\[radar\] must be a table"),
        ],
    )
    def test_wrong_types(self, mutate, match):
        d = _base()
        mutate(d)
        with pytest.raises(PlanError, match=match):
            plan_from_dict(d)

    @pytest.mark.parametrize(
        "mutate, match",
        [
            (lambda d: d.pop("area"), r"missing section \[area\]"),
            (lambda d: d["radar"].pop("position_m"), r"missing key\(s\) in radar: position_m"),
            (lambda d: d["walls"][0].pop("end_m"), r"missing key\(s\) in walls\[0\]: end_m"),
            (lambda d: d["area"].update(step_m=0.0), r"step_m must be > 0"),
            (lambda d: d["area"].update(step_m=0.3), r"not a multiple of step_m"),
            (lambda d: d["area"].update(max_m=[1.0, 1.0]), r"x max \(1.0\) must be greater"),
            (
                lambda d: d.update(propagation={"max_bounces": 9}),
                r"max_bounces must be .* \[0, 4\]",
            ),
            (lambda d: d.update(propagation={"reflection_loss_db": -1}), r"reflection_loss_db"),
            (lambda d: d["radar"].update(fov_deg=0), r"fov_deg must be in \(0, 360\]"),
        ],
    )
    def test_bad_values(self, mutate, match):
        d = _base()
        mutate(d)
        with pytest.raises(PlanError, match=match):
            plan_from_dict(d)

    def test_grid_over_memory_budget(self):
        d = _base(
            area={"min_m": [-100.0, -100.0], "max_m": [100.0, 100.0], "step_m": 0.1}, walls=[]
        )
        with pytest.raises(
            PlanError,
            match=r"grid 2000 x 2000 = 4000000 cells needs about "
            r"[\d.]+ MB \(path table [\d.]+ MB .*bases "
            r"[\d.]+ MB for N = 300, M = 3\), over "
            r"limits.memory_budget_mb = 256 MB",
        ):
            plan_from_dict(d)
        d["limits"] = {"memory_budget_mb": 1e6}
        assert plan_from_dict(d).n_cells == 4_000_000  # nothing allocated yet

    def test_estimate_is_exact_formula(self):
        p = t_junction_plan()
        est = estimate_bytes(p)
        assert est["total"] == est["path_table"] + est["trace_workspace"] + est["bases"]
        assert est["total"] < 30e6

    def test_direct_construction_validates(self):
        with pytest.raises(PlanError, match="zero length"):
            Plan((Wall((1.0, 1.0), (1.0, 1.0)),), (0.0, 0.0), (1.0, 1.0), (2.0, 2.0))


class TestToml:
    def test_round_trip(self, tmp_path):
        p = t_junction_plan(max_bounces=3, fov_rad=math.radians(150.0), reflection_loss_db=4.5)
        path = tmp_path / "plan.toml"
        path.write_text(plan_to_toml(p))
        q = load_plan(path)
        assert q == p
        assert plan_from_dict(plan_to_dict(p)) == p

    def test_docstring_example_is_valid(self):
        doc = plan_module.__doc__
        block = doc.split("Sections and keys (defaults in brackets)::", 1)[1]
        block = block.split("Validation", 1)[0]
        data = tomllib.loads(textwrap.dedent(block))
        p = plan_from_dict(data)
        assert p.name == "t-junction" and p.shape == (40, 40)
        assert p.radar_yaw_rad == pytest.approx(math.pi / 2)

    def test_load_errors(self, tmp_path):
        with pytest.raises(PlanError, match=r"cannot read the plan"):
            load_plan(tmp_path / "missing.toml")
        bad = tmp_path / "bad.toml"
        bad.write_text("[radar\nposition_m = 1")
        with pytest.raises(PlanError, match=r"bad.toml: invalid TOML"):
            load_plan(bad)
        wrong = tmp_path / "wrong.toml"
        wrong.write_text('[radar]\nposition_m = [0, 0]\ncolour = "red"\n')
        with pytest.raises(PlanError, match=r"wrong.toml: unknown key\(s\) in radar: colour"):
            load_plan(wrong)
