"""The explorer in a real browser: headless Chromium (Debian's chromium and chromium-driver,
which .ci/run installs) driven by Selenium. Skipped, with the reason, where either is absent."""

import io
import logging
import shutil
import threading
import time

import numpy as np
import pytest
from explorer_run import make_run

from multinav.explorer.server import serve
from multinav.models.policy import Policy
from multinav.world.batch import SceneBatch
from multinav.world.scenarios import Scenario

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install -e '.[dev]')")
pytestmark = pytest.mark.skipif(not (CHROMIUM and DRIVER),
                                reason="no Chromium here: apt-get install chromium chromium-driver")  # fmt: skip
WIDTH, HEIGHT = 1300, 1000
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--window-size={WIDTH},{HEIGHT}", "--force-device-scale-factor=1")  # fmt: skip


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from default_params import default_params_file

    root = tmp_path_factory.mktemp("run")
    params, rows = make_run(root, default_params_file(root))
    httpd = serve(root, params, port=0)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/", rows
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (*FLAGS, f"--user-data-dir={tmp_path_factory.mktemp('chromium')}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    yield driver
    driver.quit()


def wait(driver, script: str, timeout: float = 90.0):
    """The value of ``script`` once truthy."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for: {script}")


def open_scene(driver, url: str, group: str, b: str = "") -> None:
    from selenium.webdriver.support.ui import Select

    driver.get(url)
    wait(driver, "return document.body.dataset.ready === 'true'")
    Select(driver.find_element("id", "controller-b")).select_by_value(b)
    Select(driver.find_element("id", "group")).select_by_visible_text(group)  # loads and runs the scene
    wait(driver, "return document.body.dataset.ready === 'true' && explorer.source.id.includes(arguments[0])"
         .replace("arguments[0]", repr(group)))  # fmt: skip
    wait(driver, f"return explorer.panels.length === {2 if b else 1} && explorer.panels.every(p => p.episode)")


def shown_controls(driver, panel: str) -> np.ndarray:
    rows = driver.find_elements("css selector", f"#panel-{panel} table.controls tbody tr")
    return np.array([[float(r.find_element("css selector", c).text) for c in ("td.pedal", "td.steering")]
                     for r in rows])  # fmt: skip


def test_the_slider_steps_the_episode_and_the_controls_follow(site, browser):
    url, _ = site
    open_scene(browser, url, "v3_o2")
    steps = browser.execute_script("return explorer.panels[0].episode.steps")
    slider = browser.find_element("id", "step")
    assert int(slider.get_attribute("max")) == steps > 10
    from selenium.webdriver.common.keys import Keys

    for _ in range(7):
        slider.send_keys(Keys.ARROW_RIGHT)
    assert browser.find_element("id", "step-label").text == f"step 7 / {steps}"
    applied = browser.execute_script("return explorer.panels[0].episode.controls[7]")
    np.testing.assert_allclose(shown_controls(browser, "A"), applied, atol=5e-4)
    matrix = browser.execute_script(
        "return JSON.parse(document.querySelector('#panel-A canvas.attention').dataset.matrix)")
    expected = np.mean(browser.execute_script("return explorer.panels[0].episode.attention[7]"), axis=0)
    np.testing.assert_allclose(matrix, expected, atol=1e-9)


def test_dragging_a_vehicle_shows_the_policys_controls_for_the_edited_scene(site, browser):
    from selenium.webdriver.common.action_chains import ActionChains

    url, _ = site
    open_scene(browser, url, "v3_o2")
    canvas = browser.find_element("css selector", "#panel-A canvas.scene")
    x, y = browser.execute_script("return explorer.scene.states[1].slice(0, 2)")
    u, v = browser.execute_script("return explorer.toPixel(0, arguments[0], arguments[1])", x, y)
    ticket = browser.execute_script("return document.body.dataset.inspected || '0'")
    start = (u - canvas.size["width"] / 2, v - canvas.size["height"] / 2)  # offsets from the centre
    ActionChains(browser).move_to_element_with_offset(canvas, *start).click_and_hold() \
        .move_by_offset(30, -20).move_by_offset(10, -5).release().perform()  # fmt: skip
    wait(browser, f"return (document.body.dataset.inspected || '0') !== '{ticket}'")
    scene = browser.execute_script("return explorer.scene")
    moved = np.asarray(scene["states"])
    assert np.hypot(moved[1, 0] - x, moved[1, 1] - y) > 1.0  # the drag moved vehicle 1
    scenario = Scenario(moved, np.asarray(scene["targets"]), np.asarray(scene["obstacles"]).reshape(-1, 3))
    expected = Policy.load("original")(SceneBatch.from_scenarios([scenario]))[0]
    np.testing.assert_allclose(shown_controls(browser, "A"), expected, atol=5e-4)
    assert "edited state" in browser.find_element("css selector", "#panel-A .outcome").text


def test_side_by_side_view_and_its_screenshot(site, browser, tmp_path):
    from PIL import Image

    url, _ = site
    open_scene(browser, url, "v3_o2", b="pursuit")
    titles = [e.text for e in browser.find_elements("css selector", ".panel h2")]
    assert titles == ["A: released checkpoint", "B: pursuit"]
    browser.execute_script("explorer.step = 25; drawAll();")
    page = Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB")
    assert list(page.size) == browser.execute_script("return [window.innerWidth, window.innerHeight]")
    panels = browser.find_element("id", "panels")
    image = Image.open(io.BytesIO(panels.screenshot_as_png)).convert("RGB")
    assert abs(image.size[0] - panels.size["width"]) <= 1 and image.size[0] > 900  # two panels side by side
    for name in ("A", "B"):
        scene = browser.find_element("css selector", f"#panel-{name} canvas.scene")
        pixels = np.asarray(Image.open(io.BytesIO(scene.screenshot_as_png)).convert("RGB")).reshape(-1, 3)
        drawn = (255 - pixels.astype(int)).sum(1) > 60
        colours = {tuple(p) for p in pixels[drawn]}
        print(f"scene {name}: {drawn.mean():.4f} of its pixels drawn, {len(colours)} colours")
        assert drawn.mean() > 0.005 and len(colours) > 20  # vehicles, paths, targets, obstacles
    heat = browser.find_element("css selector", "#panel-A canvas.attention")
    cells = np.asarray(Image.open(io.BytesIO(heat.screenshot_as_png)).convert("RGB"))
    greys = {tuple(p) for p in cells.reshape(-1, 3) if p[0] == p[1] == p[2]}
    assert len(greys) > 5  # grey levels of the logits (3 x 5 cells here, the diagonal 0)
    image.save(tmp_path / "side_by_side.png")  # pytest keeps the last runs' tmp folders: the picture


def test_a_bad_edit_is_named_on_the_page_and_in_the_log(site, browser, caplog):
    url, _ = site
    open_scene(browser, url, "v3_o2")
    from selenium.webdriver.common.keys import Keys

    speed = browser.find_element("css selector", "#panel-A tr[data-vehicle='0'] input.speed")
    with caplog.at_level(logging.WARNING, logger="multinav.explore"):
        speed.send_keys(Keys.CONTROL, "a")
        speed.send_keys("99", Keys.ENTER)
        message = wait(browser, "return document.querySelector('#message.error')?.textContent")
    assert message == "vehicle 0: speed 99 m/s is beyond the top speed 20"
    assert any("beyond the top speed" in r.getMessage() for r in caplog.records)
    assert "Traceback" not in browser.page_source
