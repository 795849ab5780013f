"""The explorer's scenes, episodes, API and static export (the browser tests: test_explorer_browser.py)."""

import json
import re
import threading
import urllib.error
import urllib.request

import numpy as np
import pytest
from explorer_run import make_run, scene_json

from multinav.evaluation.controllers import load_controller
from multinav.evaluation.runner import evaluate_policy
from multinav.explorer.catalog import Catalog, CatalogError
from multinav.explorer.export import static_data
from multinav.explorer.page import page
from multinav.explorer.playback import DIGITS, inspect, play
from multinav.explorer.scenes import Scene, SceneError, arena_extent, scene_from_json
from multinav.explorer.server import serve
from multinav.models.policy import Policy
from multinav.reporting.attention import attention_over_episode
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from default_params import default_params_file

    root = tmp_path_factory.mktemp("run")
    params, rows = make_run(root, default_params_file(root))
    return root, params, rows


@pytest.fixture(scope="module")
def server(run):
    root, params, _ = run
    httpd = serve(root, params, port=0)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def _call(url: str, body: dict | None = None, raw: bytes | None = None) -> tuple[int, dict]:
    data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
    request = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=120) as response:
            return response.status, json.loads(response.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


@pytest.mark.parametrize("change, message", [
    (lambda s: s.update(states=[]), "no vehicle"),
    (lambda s: s.update(targets=s["targets"][:1]), "3 vehicles but 1 targets"),
    (lambda s: s["states"][1].__setitem__(0, 500.0), r"vehicle 1 at \(500.0, .*\) m lies outside the arena"),
    (lambda s: s["targets"][0].__setitem__(1, -80.0), "target 0 at .* outside the arena"),
    (lambda s: s["obstacles"][1].__setitem__(2, 0.0), r"obstacle 1: radius 0 m is outside \(0, 10\]"),
    (lambda s: s["states"][2].__setitem__(3, 25.0), "vehicle 2: speed 25 m/s is beyond the top speed 20"),
    (lambda s: s["states"][0].__setitem__(0, float("nan")), "states: holds a number that is not finite"),
    (lambda s: s.update(obstacles=[[1, 2]]), r"obstacles: expected rows of 3 numbers, got shape \[1, 2\]"),
    (lambda s: s.update(states=[[0.0, 5.0 * k, 0.0, 0.0] for k in range(300)],
                        targets=[[0.0, 0.0, 0.0]] * 300), "300 vehicles: this layout holds at most"),
])  # fmt: skip
def test_a_scene_the_layout_cannot_hold_is_refused_with_its_reason(run, change, message):
    _, params, rows = run
    scene = scene_json(rows[1][2])
    change(scene)
    with pytest.raises(SceneError, match=message):
        scene_from_json(scene, params.sample.layout, params.world)


def test_the_arena_holds_every_sampled_scene_and_a_scene_round_trips(run):
    _, params, rows = run
    extent = arena_extent(params.sample.layout)
    for _, _, scenario in rows:
        scene = scene_from_json(scene_json(scenario), params.sample.layout, params.world)
        assert np.abs(scene.states[:, :2]).max() < extent
        np.testing.assert_array_equal(scene.states, scenario.starts)
        assert Scene(**{k: np.asarray(v) for k, v in scene.to_json().items()}).to_json() == scene.to_json()


@pytest.mark.parametrize("controller", ["original", "pursuit"])
def test_an_episode_has_the_evaluators_outcome_vehicle_for_vehicle(run, controller):
    """The explorer plays one scene alone; the evaluator steps a batch of all: the same episode.
    (A model's float32 forward differs in the last bits between batch layouts, which the closed
    loop can grow over many steps: its states are compared over the first 30.)"""
    root, params, rows = run
    catalog = Catalog(root, params)
    policy, _ = load_controller(controller, None, params.world)
    results = evaluate_policy(policy, rows, params.evaluate, BicycleModel.from_params(params.world),
                              Footprint.from_params(params.world))  # fmt: skip
    table = {r["id"]: r for result in results for r in result.episodes.to_pylist()}
    for scenario_id, _, scenario in rows:
        episode = play(catalog.load(controller), Scene.of(scenario), params, params.evaluate.max_steps)
        expected = table[scenario_id]
        assert episode["steps"] == expected["steps"]
        assert (episode["success"], episode["collided"]) == (expected["success"], expected["collided"])
        states = np.asarray(expected["states"]).reshape(-1, scenario.n_vehicles, 4)
        horizon = None if controller == "pursuit" else 30
        np.testing.assert_allclose(episode["states"][:horizon], states[:horizon], atol=0.6 * 10**-DIGITS)
        assert len(episode["contacts"]) == episode["steps"] + 1
        assert any(episode["contacts"]) == any(expected["collided"])


def test_inspect_gives_the_policys_controls_and_each_layers_attention(run):
    root, params, rows = run
    scenario = rows[1][2]
    scene = Scene.of(scenario)
    answer = inspect(Catalog(root, params).load("original"), scene)
    policy = Policy.load("original")
    np.testing.assert_allclose(answer["controls"], policy(scene.batch())[0], atol=0.6 * 10**-DIGITS)
    layers = np.asarray(answer["attention"])
    n, m = scenario.n_vehicles, scenario.n_obstacles
    assert layers.shape == (4, n, n + m)
    assert (layers[:, np.arange(n), np.arange(n)] == 0).all()  # no self edge
    mean = attention_over_episode(policy, scenario.starts[None], scenario.targets, scenario.obstacles)[0]
    np.testing.assert_allclose(layers.mean(0), mean, atol=10**-DIGITS)
    filtered = inspect(Catalog(root, params).load("original", safety=True), scene)
    assert filtered["proposal"] == answer["controls"]
    assert inspect(Catalog(root, params).load("pursuit"), scene)["attention"] is None


def test_the_catalog_names_what_the_run_has_and_refuses_the_rest(run, tmp_path):
    root, params, _ = run
    catalog = Catalog(root, params)
    assert {c.id for c in catalog.controllers()} == {"original", "pursuit"}
    assert catalog.combinations("test") == {"v1_o0": ["test-v1_o0-000000"],
                                            "v3_o2": ["test-v3_o2-000000", "test-v3_o2-000001"]}  # fmt: skip
    with pytest.raises(CatalogError, match="no controller 'shipped/agnn' in this run"):
        catalog.load("shipped/agnn")
    with pytest.raises(CatalogError, match=r"no scenario set 'scale' \(sets: test\)"):
        catalog.rows("scale")
    (tmp_path / "reports" / "models").mkdir(parents=True)
    (tmp_path / "reports" / "models" / "agnn.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CatalogError, match="shipped/agnn: .*agnn.pt"):
        Catalog(tmp_path, params).load("shipped/agnn")


def test_the_api_answers_and_names_every_bad_request(server, run):
    _, _, rows = run
    status, catalog = _call(f"{server}/api/catalog")
    assert status == 200 and [c["id"] for c in catalog["controllers"]] == ["original", "pursuit"]
    assert catalog["sets"]["test"]["v3_o2"] == ["test-v3_o2-000000", "test-v3_o2-000001"]
    status, scenario = _call(f"{server}/api/scenario?set=test&id=test-v3_o2-000001")
    assert status == 200 and scenario["scene"] == scene_json(rows[2][2]) and scenario["max_steps"] == 200
    body = {"set": "test", "id": "test-v3_o2-000001", "controller": "pursuit"}
    status, episode = _call(f"{server}/api/episode", body)
    assert status == 200 and len(episode["states"]) == episode["steps"] + 1
    edited = scene_json(rows[2][2])
    edited["states"][0][:2] = [3.0, 4.0]
    status, answer = _call(f"{server}/api/inspect", {**body, "scene": edited})
    assert status == 200 and len(answer["controls"]) == 3
    for request, message in [
        ((f"{server}/api/scenario?set=test&id=test-v9_o9-000000",), "set 'test' holds no scenario 'test-v9_o9-000000'"),
        ((f"{server}/api/episode", {**body, "controller": "nothing"}), "no controller 'nothing' in this run"),
        ((f"{server}/api/episode", {"controller": "pursuit"}), "name a scenario (set and id) or send a scene"),
        ((f"{server}/api/inspect", {**body, "scene": {**edited, "obstacles": [[0, 0, -1]] * 2}}), "radius -1 m"),
        ((f"{server}/api/episode", None, b"{not json"), "the request is not JSON"),
    ]:  # fmt: skip
        status, answer = _call(*request)
        assert status == 400 and message in answer["error"]
    assert _call(f"{server}/api/nothing")[0] == 404


def test_the_export_holds_every_controllers_episode_and_the_page_reads_it(run):
    root, params, rows = run
    catalog = Catalog(root, params)
    ids = ["test-v3_o2-000000", "test-v1_o0-000000"]
    data = static_data(catalog, "test", ids, ["original", "pursuit"])
    html = page(data)
    embedded = re.search(r"window\.EXPLORER_DATA = (.*);\n", html).group(1)
    assert json.loads(embedded) == json.loads(json.dumps(data))
    assert data["catalog"]["sets"] == {"test": {"v3_o2": ids[:1], "v1_o0": ids[1:]}}
    for scenario_id, _, scenario in rows:
        if scenario_id in ids:
            runs = data["episodes"][scenario_id]["runs"]
            assert runs["original"] == play(catalog.load("original"), Scene.of(scenario), params, 200)
            assert runs["pursuit"]["attention"] is None
    assert page(data) == html  # the same bytes again
    with pytest.raises(ValueError, match="no controller shipped/mlp in this run"):
        static_data(catalog, "test", ids, ["shipped/mlp"])


def test_a_scale_scene_takes_its_arenas_layout_and_step_budget(run, tmp_path):
    from multinav.data.scenario_sets import draw_scale, scenarios_to_table, write_scenarios
    from multinav.explorer.server import Explorer

    _, params, _ = run
    scale = params.scale.model_copy(update={
        "scenarios_per_combination": 1,
        "fixed": params.scale.fixed.model_copy(update={"combinations": ["v8_o0"]}),
        "growing": params.scale.growing.model_copy(update={"combinations": ["v50_o25"]}),
    })  # fmt: skip
    params = params.model_copy(update={"scale": scale})
    (tmp_path / "data" / "scenarios").mkdir(parents=True)
    rows = list(draw_scale(scale, params.sample.seed, params.sample.layout))
    write_scenarios(scenarios_to_table(None, rows), tmp_path / "data" / "scenarios" / "scale.parquet")
    explorer = Explorer(Catalog(tmp_path, params))
    groups = {"fixed v8_o0": ["scale-fixed-v8_o0-000000"], "growing v50_o25": ["scale-growing-v50_o25-000000"]}
    assert explorer.catalog_json()["sets"] == {"scale": groups}
    crowd = explorer.scenario_json("scale", "scale-growing-v50_o25-000000")
    assert crowd["max_steps"] == scale.growing.max_steps(50) > params.evaluate.max_steps
    body = {"set": "scale", "id": "scale-growing-v50_o25-000000", "controller": "pursuit", "scene": crowd["scene"]}
    assert len(explorer.inspect(body)["controls"]) == 50  # the growing arena holds the edited crowd
    with pytest.raises(SceneError, match="50 vehicles: this layout holds at most|outside the arena"):
        explorer.inspect({**body, "id": None})  # the test layout does not
    episode = explorer.episode(body)
    assert 0 < episode["steps"] <= crowd["max_steps"] and len(episode["success"]) == 50
