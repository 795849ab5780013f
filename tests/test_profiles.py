"""Scale profiles: valid, switchable both ways, and the paper profile holds the paper's numbers."""

import shutil

import pytest
import yaml
from default_params import default_params_file

from multinav.params import ConfigError, load_params
from multinav.profiles import apply_profile, available


def _keys(tree, prefix=""):
    out = set()
    for key, value in tree.items():
        out |= _keys(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}"}
    return out


@pytest.fixture
def work(tmp_path):
    """A copy of params.yaml switched to the default profile."""
    default_params_file(tmp_path)
    return tmp_path


def test_profiles_set_the_same_keys(repo_root):
    names = available(repo_root / "profiles")
    assert {"default", "medium", "paper"} <= set(names)
    keys = {n: _keys(yaml.safe_load((repo_root / "profiles" / f"{n}.yaml").read_text())) for n in names}
    assert all(k == keys["default"] for k in keys.values())


def test_params_yaml_holds_one_of_the_profiles_exactly(repo_root, tmp_path):
    """The committed params.yaml is a profile, unchanged: re-applying its own profile is a no-op."""
    shutil.copy(repo_root / "params.yaml", tmp_path / "params.yaml")
    name = load_params(tmp_path / "params.yaml").profile
    assert name in available(repo_root / "profiles")
    before = (tmp_path / "params.yaml").read_text()
    assert apply_profile(name, tmp_path / "params.yaml", repo_root / "profiles") == []
    assert (tmp_path / "params.yaml").read_text() == before


def test_default_profile_is_a_fixed_point(repo_root, work):
    before = (work / "params.yaml").read_text()
    assert apply_profile("default", work / "params.yaml", repo_root / "profiles") == []
    assert (work / "params.yaml").read_text() == before


@pytest.mark.parametrize("name", ["medium", "paper"])
def test_switching_there_and_back(repo_root, work, name):
    before = (work / "params.yaml").read_text()
    changed = apply_profile(name, work / "params.yaml", repo_root / "profiles")
    assert "sample.train" in changed and "profile" in changed
    assert load_params(work / "params.yaml").profile == name
    apply_profile("default", work / "params.yaml", repo_root / "profiles")
    assert (work / "params.yaml").read_text() == before  # comments and order survive


def test_paper_profile_has_the_papers_numbers(repo_root, work):
    apply_profile("paper", work / "params.yaml", repo_root / "profiles")
    p = load_params(work / "params.yaml")
    assert sum(c.scenarios for c in p.sample.train) == 20961 and len(p.sample.train) == 11
    assert {c.scenarios for c in p.sample.test} == {4000} and len(p.sample.test) == 25
    assert (p.label.steps, p.expert.horizon) == (120, 20)
    assert (p.train.max_epochs, p.train.lr_patience, p.train.early_stop) == (500, 15, 50)
    assert (p.train.lr, p.train.weight_decay, p.train.lr_factor) == (0.01, 1e-6, 0.2)


def test_bad_profile_leaves_params_untouched(repo_root, work, tmp_path):
    before = (work / "params.yaml").read_text()
    profiles = tmp_path / "profiles"
    profiles.mkdir()
    (profiles / "broken.yaml").write_text("label:\n  steps: -5\n")
    with pytest.raises(ConfigError, match="label.steps"):
        apply_profile("broken", work / "params.yaml", profiles)
    with pytest.raises(ConfigError, match="unknown profile 'nope'; available: broken"):
        apply_profile("nope", work / "params.yaml", profiles)
    assert (work / "params.yaml").read_text() == before
