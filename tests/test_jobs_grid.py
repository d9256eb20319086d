"""Grid files -> job configs: seeds, cartesian product, overrides, exclude, CLI overrides, hashing, needs."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from jobs.grid import GridError, config_hash, expand, load, load_specs

BASE = {"name": "g", "experiment": "selftest"}


def configs(doc):
    return [s.config for s in expand({**BASE, **doc}, "g.yaml")]


def points(doc, *keys):
    return sorted(tuple(c[k] for k in keys) for c in configs(doc))


def error(doc, path="g.yaml") -> str:
    with pytest.raises(GridError) as e:
        expand({**BASE, **doc}, path)
    return str(e.value)


def test_seeds_count_and_list():
    assert [c["seed"] for c in configs({"seeds": 3})] == [0, 1, 2]
    assert [c["seed"] for c in configs({"seeds": [7, 11]})] == [7, 11]
    assert [c["seed"] for c in configs({})] == [0]  # default: one seed, 0
    for bad in (0, [], "three", True, [1, "a"]):
        assert error({"seeds": bad}).startswith("g.yaml: seeds: ")


def test_cartesian_product_with_shared_config_and_defaults():
    cfgs = configs({"seeds": 2, "grid": {"steps": [1, 2, 3], "sleep_s": [0.0, 0.5]}, "config": {"checkpoint_every": 4}})
    assert len(cfgs) == 12
    assert len({config_hash("g", "selftest", c) for c in cfgs}) == 12
    assert sorted((c["steps"], c["sleep_s"], c["seed"]) for c in cfgs) == sorted(
        (st, sl, se) for st in (1, 2, 3) for sl in (0.0, 0.5) for se in (0, 1))
    for c in cfgs:
        assert c["checkpoint_every"] == 4
        assert c["fail_at_step"] is None and c["artefact"] is False  # schema defaults filled in
        assert list(c) == sorted(c)
    assert points({"grid": {"steps": 5}}, "steps") == [(5,)]  # a scalar axis is one value


def test_overrides_match_and_set():
    doc = {"seeds": 2, "grid": {"steps": [1, 2]}, "config": {"sleep_s": 0.0},
           "overrides": [{"match": {"steps": 2}, "set": {"sleep_s": 0.25}},
                         {"match": {"steps": 2, "seed": 1}, "set": {"checkpoint_every": 3}},
                         {"match": {"sleep_s": 0.0}, "set": {"nan_at_step": 9}}]}
    got = {(c["steps"], c["seed"]): (c["sleep_s"], c["checkpoint_every"], c["nan_at_step"]) for c in configs(doc)}
    assert got == {(1, 0): (0.0, 0, 9), (1, 1): (0.0, 0, 9),
                   (2, 0): (0.25, 0, 9), (2, 1): (0.25, 3, 9)}  # match sees config + point + seed
    assert "overrides[0]" in error({"overrides": [{"match": {"steps": 1}}]})
    assert "overrides[0]" in error({"overrides": [{"match": {}, "set": {}, "when": 1}]})
    msg = error({"grid": {"steps": [1, 2]}, "overrides": [{"match": {"steps": 2}, "set": {"sleep_s": "slow"}}]})
    assert msg.startswith("g.yaml: overrides[0].set.sleep_s: expected float")


def test_exclude():
    doc = {"seeds": 2, "grid": {"steps": [1, 2, 3]}, "exclude": [{"steps": 2}, {"steps": 3, "seed": 0}]}
    assert points(doc, "steps", "seed") == [(1, 0), (1, 1), (3, 1)]
    assert error({"grid": {"steps": [1]}, "exclude": [{"steps": 1}]}) == "g.yaml: exclude: the grid has no jobs left"
    assert error({"grid": {"steps": []}}).startswith("g.yaml: grid.steps: empty list")


def test_cli_overrides(tmp_path):
    path = tmp_path / "paper.yaml"
    path.write_text(yaml.safe_dump({**BASE, "name": "paper", "seeds": 5, "grid": {"sleep_s": [0.0, 1.0]},
                                    "config": {"steps": 1000}}))
    specs = load_specs(path, ["seeds=1", "config.steps=5", "name=x_smoke", "config.checkpoint_every=2"])
    assert {s.grid for s in specs} == {"x_smoke"}
    assert sorted((s.config["seed"], s.config["steps"], s.config["sleep_s"], s.config["checkpoint_every"])
                  for s in specs) == [(0, 5, 0.0, 2), (0, 5, 1.0, 2)]
    assert load(path, ["grid.steps=[1, 2]"])["grid"] == {"sleep_s": [0.0, 1.0], "steps": [1, 2]}
    with pytest.raises(GridError, match="key=value"):
        load(path, ["seeds"])
    with pytest.raises(GridError, match="name.x.*not a mapping"):
        load(path, ["name.x=1"])


def test_canonical_hash_ignores_key_order_only():
    a = config_hash("g", "selftest", {"steps": 3, "seed": 0, "sleep_s": 0.5})
    b = config_hash("g", "selftest", {"sleep_s": 0.5, "seed": 0, "steps": 3})
    assert a == b and len(a) == 64
    assert a != config_hash("g", "selftest", {"steps": 4, "seed": 0, "sleep_s": 0.5})
    assert a != config_hash("h", "selftest", {"steps": 3, "seed": 0, "sleep_s": 0.5})  # grid name counts
    # the same grid written in another order gives the same jobs
    one = expand({**BASE, "grid": {"steps": [1, 2], "sleep_s": [0.0]}, "config": {"checkpoint_every": 1}})
    two = expand({"config": {"checkpoint_every": 1}, "grid": {"sleep_s": [0.0], "steps": [1, 2]}, **BASE})
    assert sorted(s.config_hash for s in one) == sorted(s.config_hash for s in two)


def test_priority_and_max_attempts():
    (spec,) = expand({**BASE, "priority": 5, "max_attempts": 2})
    assert (spec.priority, spec.max_attempts) == (5, 2)
    (spec,) = expand(BASE)
    assert (spec.priority, spec.max_attempts) == (0, 3)
    assert error({"max_attempts": 0}).startswith("g.yaml: max_attempts:")
    assert error({"priority": "high"}).startswith("g.yaml: priority:")


def test_needs_declaration():
    doc = {"seeds": 2, "grid": {"steps": [1, 2]},
           "needs": {"input": {"grid": "prod", "artefact": "selftest_output", "match": ["seed"], "where": {"steps": 7}}}}
    specs = expand({**BASE, **doc})
    assert len(specs) == 4
    for s in specs:
        (need,) = s.needs
        assert (need.name, need.grid, need.artefact) == ("input", "prod", "selftest_output")
        assert need.match == {"seed": s.config["seed"], "steps": 7}
        assert s.config["input"] is None  # filled in with the artefact's path when claimed
    (s, *_) = expand({**BASE, "needs": {"input": {"grid": "prod", "match": "seed"}}})
    assert s.needs[0].artefact == "input"  # the artefact name defaults to the parameter's
    assert s.needs[0].match == {"seed": 0}
    assert error({"needs": {"input": {"grid": "p", "match": ["colour"]}}}).startswith("g.yaml: needs.input.match:")
    assert error({"needs": {"input": {"grid": "p", "when": 1}}}).startswith("g.yaml: needs.input.when: unknown key")
    assert error({"needs": {"input": {"match": ["seed"]}}}).startswith("g.yaml: needs.input:")
    assert error({"needs": {"nosuchparam": {"grid": "p"}}}).startswith("g.yaml: needs.nosuchparam: unknown parameter")


@pytest.mark.parametrize("doc, key", [
    ({"experiment": "nope"}, "experiment"),
    ({"config": {"steps": "ten"}}, "config.steps"),
    ({"grid": {"steps": [1, "two"]}}, "grid.steps"),
    ({"config": {"stepz": 3}}, "config.stepz"),
    ({"grid": {"stepz": [3]}}, "grid.stepz"),
    ({"config": {"steps": -1}}, "config.steps"),
    ({"config": {"steps": 1}, "grid": {"steps": [2]}}, "config.steps"),
    ({"config": {"seed": 1}}, "seed"),
    ({"seed": 3}, "seed"),
    ({"name": ""}, "name"),
    ({"grid": [1, 2]}, "grid"),
])
def test_errors_name_the_file_and_key(doc, key):
    msg = error(doc, "grids/x.yaml")
    assert msg.startswith(f"grids/x.yaml: {key}: "), msg
    assert "\n" not in msg


def test_typo_hint():
    assert "did you mean 'steps'" in error({"config": {"stepz": 3}})


def test_bad_yaml(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: g\nexperiment: selftest\ngrid: {steps: [1, 2\n")
    with pytest.raises(GridError, match=r"bad\.yaml: invalid YAML: line \d+, column \d+"):
        load(path)
    path.write_text("- just\n- a list\n")
    with pytest.raises(GridError, match="must be a YAML mapping"):
        load(path)
    with pytest.raises(GridError, match="cannot read grid file"):
        load(tmp_path / "missing.yaml")


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "grids").rglob("*.yaml")),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_grid_expands_into_valid_jobs(path, tmp_path, monkeypatch):
    """Each grid file under grids/ loads, expands and validates against its experiment's schema (what
    jobs.submit checks before writing anything), and no two of its jobs are the same job. The grids of
    data sets this machine cannot have are refused, naming the files they expect."""
    monkeypatch.setenv("RPP_DATA", str(tmp_path))  # empty: whatever data this machine has is not read
    if path.parent.name == "paper" and path.name in ("cifar10.yaml", "uci.yaml"):
        with pytest.raises(GridError, match=f"not found: .*{tmp_path}/"):
            load_specs(path, [], allow_large=True)
        return
    specs = load_specs(path, [], allow_large=True)
    assert specs
    hashes = [s.config_hash for s in specs]
    assert len(set(hashes)) == len(hashes)
