import json
import ast
from pathlib import Path

import pytest

from splatrl.config import deep_update
from splatrl.pipeline import STAGES, make_job, ordered, plan, run_spec, source_digest, source_files


def keys(cfg):
    return {name: job.key for name, job in plan(cfg).items()}


def test_keys_are_deterministic_and_short(base_config):
    a, b = keys(base_config), keys(base_config)
    assert a == b
    assert all(len(k) == 12 and int(k, 16) >= 0 for k in a.values())
    assert len(set(a.values())) == len(a)


def test_later_value_leaves_earlier_keys(base_config):
    base = keys(base_config)
    changed = keys(deep_update(base_config, {"dataset": {"n_train": 100}}))
    assert changed["target"] == base["target"]
    for stage in ("dataset", "coarse_gs", "psnr_grid", "reward_model"):
        assert changed[stage] != base[stage], stage
    # A value read by the target stage changes everything below it.
    t = keys(deep_update(base_config, {"target": {"span_m": 2.0}}))
    assert all(t[s] != base[s] for s in base)


def test_every_psnr_grid_reads_the_one_ground_truth_of_its_lattice(base_config):
    """The lattice's ground truth is one job per dataset and lattice, an input of every PSNR grid
    (and so of the geometric grid beside it); its key follows the lattice (views, image size, the
    ray tracer's shading), not the grid's scoring or the models."""
    jobs = plan(base_config)
    grids = [j for j in jobs.values() if j.stage == "psnr_grid"]
    assert len(grids) == 5 and all(g.inputs["lattice_gt"] is jobs["lattice_gt"] for g in grids)
    assert jobs["lattice_gt"].inputs == {"target": jobs["target"], "dataset": jobs["dataset"]}
    base = keys(base_config)
    for same in ({"psnr_grid": {"psnr_low_db": 15.0, "measure": "target"}}, {"geo_grid": {"depth_tol": 0.05}},
                 {"gs": {"iterations": 100}}):
        k = keys(deep_update(base_config, same))
        assert k["lattice_gt"] == base["lattice_gt"] and k["psnr_grid"] != base["psnr_grid"], same
    for other in ({"psnr_grid": {"n_views": 100}}, {"psnr_grid": {"width": 64}}, {"render": {"shininess": 20.0}}):
        assert keys(deep_update(base_config, other))["lattice_gt"] != base["lattice_gt"], other


def test_setting_a_value_back_restores_the_key(base_config):
    base = keys(base_config)
    other = keys(deep_update(base_config, {"orbit": {"sun_elevation_deg": 10.0}}))
    assert other["dataset"] != base["dataset"] and other["target"] == base["target"]
    assert keys(deep_update(base_config, {"orbit": {"sun_elevation_deg": 0.0}})) == base


def test_seed_is_part_of_keys_that_use_it(base_config):
    base = keys(base_config)
    s = keys(deep_update(base_config, {"seed": 7}))
    assert s["target"] == base["target"]  # the target draws no random numbers
    assert s["dataset"] != base["dataset"]


def test_source_files_follow_imports_transitively():
    import splatrl

    root = Path(splatrl.__file__).parent
    rel = lambda mod: {str(f.relative_to(root)) for f in source_files(mod)}  # noqa: E731
    gs = rel(STAGES["coarse_gs"].module)
    # Function-level and indirect imports count, with package __init__ files and the C source.
    assert {"stages/coarse_gs.py", "gs/train.py", "gs/model.py", "core/sh.py", "render/dataset.py"} <= gs
    assert {"__init__.py", "gs/__init__.py", "gs/csrc/raster.c", "config.py"} <= gs
    assert "env/inspection.py" not in gs
    target = rel(STAGES["target"].module)
    assert "target/spacecraft.py" in target and not any(f.startswith("gs/") for f in target)
    with pytest.raises(FileNotFoundError):
        source_files("splatrl.no_such_module")


def _tree_imports(text: str) -> set[str]:
    """The splatrl names of every import statement in ``text``'s whole syntax tree."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.split(".")[0] == "splatrl")
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "splatrl":
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def test_import_scan_equals_the_syntax_tree_on_every_source_file(tmp_path):
    import splatrl
    from splatrl.pipeline.keys import _parsed_imports

    files = sorted(Path(splatrl.__file__).parent.rglob("*.py"))
    assert len(files) > 50
    for f in files:
        st = f.stat()
        assert set(_parsed_imports(str(f), st.st_mtime_ns, st.st_size)) == _tree_imports(f.read_text()), f
    # Forms the scan must follow: parentheses over lines, a backslash, function level, a list.
    text = ("import os, splatrl.a as a\nfrom splatrl.b import (\n    c,  # (\n    d,\n)\n"
            "def f():\n    from splatrl.e \\\n        import g\n    return 1\nx = '(import splatrl.h'\n")
    p = tmp_path / "m.py"
    p.write_text(text)
    got = _parsed_imports(str(p), 0, len(text))
    assert set(got) == _tree_imports(text) == {"splatrl.a", "splatrl.b", "splatrl.b.c", "splatrl.b.d",
                                                "splatrl.e", "splatrl.e.g"}  # fmt: skip


def test_source_digest_changes_with_a_dependency(tmp_path):
    pkg = tmp_path / "splatrl"
    (pkg / "sub" / "csrc").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "stage.py").write_text("def run():\n    from splatrl.sub import helper\n")
    (pkg / "sub" / "helper.py").write_text("X = 1\n")
    (pkg / "sub" / "csrc" / "k.c").write_text("int k;\n")
    (pkg / "other.py").write_text("Y = 1\n")
    d0 = source_digest("splatrl.sub.stage", pkg)
    (pkg / "other.py").write_text("Y = 2\n")  # not imported: same digest
    assert source_digest("splatrl.sub.stage", pkg) == d0
    source_files.cache_clear()
    (pkg / "sub" / "helper.py").write_text("X = 2\n")
    d1 = source_digest("splatrl.sub.stage", pkg)
    assert d1 != d0
    (pkg / "sub" / "csrc" / "k.c").write_text("int k2;\n")
    assert source_digest("splatrl.sub.stage", pkg) != d1


def test_ordered_lists_upstream_first(base_config):
    names = [j.stage for j in ordered(plan(base_config)["reward_model"])]
    assert names.index("target") < names.index("dataset") < names.index("coarse_gs") < names.index("psnr_grid")
    assert names[-1] == "reward_model" and len(names) == len(set(names))


def test_make_job_checks_roles(base_config):
    with pytest.raises(ValueError, match="roles"):
        make_job("dataset", base_config)


def test_run_spec_is_atomic(tmp_path, base_config, monkeypatch):
    job = plan(base_config)["target"]
    spec = job.spec(tmp_path)
    out = run_spec(spec)
    assert (out / "target.json").exists() and json.loads((out / "stage.json").read_text())["key"] == job.key
    # A failing stage leaves neither the key's folder nor its temporary folder.
    import splatrl.stages.target as tgt

    def boom(cfg, inputs, out):
        (Path(out) / "partial.txt").write_text("half")
        raise RuntimeError("stage failed")

    monkeypatch.setattr(tgt, "run", boom)
    spec2 = plan(deep_update(base_config, {"target": {"span_m": 2.2}}))["target"].spec(tmp_path)
    with pytest.raises(RuntimeError):
        run_spec(spec2)
    assert not Path(spec2["out"]).exists()
    assert not list(Path(spec2["out"]).parent.glob(".tmp-*"))


def test_missing_input_is_a_clear_error(tmp_path, base_config):
    spec = plan(base_config)["dataset"].spec(tmp_path)
    with pytest.raises(FileNotFoundError, match="input 'target'"):
        run_spec(spec)


def test_plan_of_a_config_without_a_read_key_is_a_config_error(base_config):
    """A stage reading a key the config lacks fails with ConfigError naming it (not a KeyError)."""
    from splatrl.config import ConfigError

    cfg = deep_update(base_config, {})
    del cfg["reward_model"]
    with pytest.raises(ConfigError, match=r"config key 'reward_model' is required by a stage"):
        plan(cfg)


def test_config_slice_is_canonical(base_config):
    """The slice a job runs with (and hashes) spells every number-typed value as a float."""
    job = plan(deep_update(base_config, {"psnr_grid": {"psnr_low_db": 20, "psnr_high_db": 35}}))["psnr_grid"]
    assert job.cfg["psnr_grid"]["psnr_low_db"] == 20.0 and type(job.cfg["psnr_grid"]["psnr_low_db"]) is float
    assert type(job.cfg["psnr_grid"]["n_views"]) is int


def test_stage_json_is_the_same_for_any_results_root(tmp_path, base_config):
    """stage.json names inputs as <stage>/<key>, so two results roots give identical records."""
    a, b = tmp_path / "a", tmp_path / "b"
    jobs = plan(base_config)
    for root in (a, b):
        run_spec(jobs["target"].spec(root))
    ra = (jobs["target"].path(a) / "stage.json").read_bytes()
    assert ra == (jobs["target"].path(b) / "stage.json").read_bytes()
    spec = jobs["dataset"].spec(a)
    assert spec["inputs"]["target"].endswith(f"target/{jobs['target'].key}")


def test_iteration2_warm_start_changes_only_the_second_iteration(base_config):
    on = plan(deep_update(base_config, {"iteration2": {"warm_start": True}}))
    off = plan(deep_update(base_config, {"iteration2": {"warm_start": False}}))
    assert "init_policy" in on["train_policy_splatrl_2"].inputs and "init_policy" not in off["train_policy_splatrl_2"].inputs
    changed = {n for n in on if on[n].key != off[n].key}
    assert {"train_policy_splatrl_2", "rollout_splatrl_2", "refine_splatrl_62", "table1"} <= changed
    assert not changed & {"train_policy_splatrl_1", "rollout_splatrl_1", "refine_splatrl_31", "refine_coverage_31"}


def assert_only_iteration2_changed(a: dict, b: dict) -> None:
    """Plans ``a`` and ``b`` differ in the second iteration's jobs and not in the first's."""
    changed = {n for n in a if a[n].key != b[n].key}
    assert {"train_policy_splatrl_2", "rollout_splatrl_2", "refine_splatrl_62"} <= changed
    assert not changed & {"train_policy_splatrl_1", "rollout_splatrl_1", "refine_splatrl_31", "train_policy_coverage"}


def test_iteration2_prior_views_wires_the_first_rollout_into_the_second_training(base_config):
    on = plan(deep_update(base_config, {"iteration2": {"prior_views": True, "start": "random"}}))
    off = plan(deep_update(base_config, {"iteration2": {"prior_views": False, "start": "random"}}))
    assert on["train_policy_splatrl_2"].inputs["previous"].key == on["rollout_splatrl_1"].key
    assert "previous" not in off["train_policy_splatrl_2"].inputs
    assert_only_iteration2_changed(on, off)


def test_policy_env_factory_starts_episodes_with_the_previous_views(tmp_path):
    import numpy as np
    import pandas as pd

    from splatrl.rl.train import previous_views, with_prior_views
    from splatrl.env import inspection as E

    prev = tmp_path / "rollout"
    prev.mkdir()
    pd.DataFrame({"view_x": [0.0, 1.0], "view_y": [1.0, 0.0], "view_z": [0.0, 0.0]}).to_csv(prev / "captures.csv")
    views = previous_views(prev)
    env = with_prior_views(lambda: E.SplatRLInspectionEnv(), views)()
    np.testing.assert_array_equal(env.default_prior_views, views)
    obs, _ = env.reset(options={"state": [0.0, 120.0, 0.0, 0.0, 0.0, 0.0]})
    assert obs[13] == 0.0  # +y was a previous view


def test_iteration2_start_continue_trains_from_where_the_first_rollout_ended(base_config):
    cont = plan(deep_update(base_config, {"iteration2": {"prior_views": False, "start": "continue"}}))
    rand = plan(deep_update(base_config, {"iteration2": {"prior_views": True, "start": "random"}}))
    job = cont["train_policy_splatrl_2"]
    assert job.cfg["variant"] == {"kind": "splatrl", "iteration": 2, "start": "continue"}
    assert job.inputs["previous"].key == cont["rollout_splatrl_1"].key  # continue implies the prior views
    assert "start" not in rand["train_policy_splatrl_2"].cfg["variant"]
    assert_only_iteration2_changed(cont, rand)


def test_policy_env_factory_continue_starts_at_the_previous_end(tmp_path, base_config):
    import json

    import numpy as np
    import pandas as pd

    from splatrl.rl.train import policy_env_factory
    from splatrl.reward.model import REWARD_MAP_FILE

    prev = tmp_path / "rollout"
    prev.mkdir()
    pd.DataFrame({"view_x": [0.0], "view_y": [1.0], "view_z": [0.0]}).to_csv(prev / "captures.csv")
    end = [30.0, -40.0, 5.0, 0.01, 0.02, -0.01]
    (prev / "metrics.json").write_text(json.dumps({"final_state": end, "final_true_anomaly": 2.5}))
    cfg = deep_update(base_config, {"env": {"init_velocity_sigma_mps": 0.0},
                                    "variant": {"kind": "splatrl", "iteration": 2, "start": "continue"}})
    rm = tmp_path / "rm"
    rm.mkdir()
    from splatrl.reward.model import SunSHRewardMap

    rng = np.random.default_rng(0)  # a small Sun -> 25-coefficient MLP: any map will do here
    SunSHRewardMap([rng.normal(size=(8, 3)), 0.01 * rng.normal(size=(25, 8))], [np.zeros(8), np.zeros(25)],
                   4).save(rm / REWARD_MAP_FILE)
    env = policy_env_factory(cfg, "splatrl", {"reward_model": rm, "previous": prev})()
    for seed in (0, 1):
        env.reset(seed=seed)
        np.testing.assert_allclose(env.state, end)
        assert env.true_anomaly == pytest.approx(2.5)
    with pytest.raises(KeyError, match="previous"):
        policy_env_factory(cfg, "splatrl", {"reward_model": rm})


def test_completion_study_plans_every_seed_and_perturbation(base_config):
    cfg = deep_update(base_config, {"completion": {"seeds": [0, 3], "perturb_ulp": [1, -1]}})
    jobs = plan(cfg)
    job = jobs["completion_summary"]
    assert sorted(job.inputs) == sorted(f"{r}_seed{s}_ulp{u}" for r in ("gs", "rollout1", "rollout2")
                                        for s in (0, 3) for u in ("p1", "m1"))
    gs = {job.inputs[f"gs_seed0_ulp{u}"].key for u in ("p1", "m1")} | {jobs["coarse_gs"].key}
    assert len(gs) == 3  # each perturbation is its own coarse model, none the unperturbed one
    assert job.inputs["rollout2_seed3_ulpm1"].cfg["variant"]["iteration"] == 2
    base = plan(deep_update(base_config, {"completion": {"seeds": [0], "perturb_ulp": [0]}}))
    assert base["completion_summary"].inputs["rollout2_seed0_ulpp0"].key == base["rollout_splatrl_2"].key
    assert "completion_summary" not in plan(base_config)


def test_critical_path_priorities_follow_the_longest_chain(base_config):
    """The scheduling priorities (Snakemake `priority:`): every stage has a cost estimate, and
    along the experiment's critical chain each job outranks the next and every job off it that
    could compete for a core at that point."""
    import yaml

    from splatrl.pipeline import STAGES, all_jobs, critical_path, plan

    rows = yaml.safe_load((Path(__file__).resolve().parents[1] / "workflow" / "stages.yaml").read_text())["stages"]
    EST_S = {s: rows[s]["est_s"] for s in STAGES}  # every stage has one (KeyError otherwise)
    jobs = plan(base_config)
    pr = critical_path(all_jobs(jobs).values(), EST_S)
    p = {n: pr[(j.stage, j.key)] for n, j in jobs.items()}
    chain = ["coarse_gs", "psnr_grid", "reward_model", "train_policy_splatrl_1", "rollout_splatrl_1",
             "refine_splatrl_31", "psnr_grid_splatrl_31", "reward_model_splatrl_31", "train_policy_splatrl_2",
             "rollout_splatrl_2", "refine_splatrl_62", "mesh_splatrl_62", "metrics_splatrl_62", "table1"]  # fmt: skip
    assert all(p[a] > p[b] for a, b in zip(chain, chain[1:])), [(n, p[n]) for n in chain]
    # the coarse PSNR grid (first on the chain after the coarse model) beats every policy-free job
    assert p["psnr_grid"] > max(p[n] for n in ("train_policy_coverage", "control_random", "mesh_coarse",
                                                "refine_random_31", "mesh_gt_floor"))  # fmt: skip
    assert p["table1"] == EST_S["table1"] and min(pr.values()) > 0
