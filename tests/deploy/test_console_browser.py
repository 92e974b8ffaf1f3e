"""The console in a real headless Chromium, on the twin's running demo loop.

Chromium and chromedriver are Debian's (`make test` installs them)."""
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from arena.config import load_config
from deploy.commands.demo import DEFAULT_CONFIG
from deploy.console import ConsoleConfig, ConsoleHub, ConsoleServer, Snapshot
from deploy.console.session import ConsoleSession
from deploy.demo import DemoOptions, run_demo
from vision.config import camera_model

webdriver = pytest.importorskip("selenium.webdriver")
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def browser():
    if not (Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()):
        pytest.fail("the console's browser tests need Debian's chromium and chromium-driver; "
                    "`make test` installs them (apt-get install chromium chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1500,950"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=CHROMEDRIVER))
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    cfg = load_config(DEFAULT_CONFIG)
    session = ConsoleSession(cfg, camera_model(cfg), None, ConsoleConfig(port=0, fps=15), speed=2.0)
    session.start()
    out = {}
    opts = DemoOptions(out_dir=tmp_path_factory.mktemp("console-demo"), video=False, quiet=True, state="truth",
                       console=session)
    t = threading.Thread(target=lambda: out.setdefault("report", run_demo(cfg, opts)), daemon=True)
    t.start()
    deadline = time.monotonic() + 30
    while session.light is None and time.monotonic() < deadline:
        time.sleep(0.05)
    yield session
    session.hub.control("stop", "test")
    t.join(30)
    session.close()
    assert not t.is_alive(), "the demo loop did not stop when the console said stop"


def _wait(pred, timeout=10.0, step=0.001):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return False


def _severe(driver):
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def test_console_shows_the_live_run_and_its_estop_works(browser, demo, tmp_path):
    light = demo.light
    browser.get(demo.server.url)
    # The twin's camera builds its robot sprites at the first frame: that can take a while on a busy machine.
    WebDriverWait(browser, 240).until(lambda d: d.execute_script("return window.kbarena.frames") >= 3)
    # the image keeps updating, and shows the board (not a black canvas)
    f1 = browser.execute_script("return window.kbarena.frames")
    assert _wait(lambda: browser.execute_script("return window.kbarena.frames") > f1 + 2, 10, 0.05)
    mean = browser.execute_script("""
        const c = document.getElementById('image'); const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let s = 0; for (let i = 0; i < d.length; i += 4 * 97) s += d[i] + d[i + 1] + d[i + 2]; return s / (d.length / (4 * 97)) / 3;""")
    assert mean > 40
    WebDriverWait(browser, 10).until(lambda d: d.find_element(By.ID, "robots-seen").text == "15 of 15")
    assert browser.find_element(By.ID, "controller").text == "baseline"
    assert _wait(lambda: light.state == "armed", 10)
    WebDriverWait(browser, 10).until(lambda d: d.find_element(By.ID, "light-state").text == "armed")

    # e-stop: the light is safe within 300 ms of the click. The page notes when
    # its button was clicked (the same wall clock: one machine); WebDriver's own
    # round trip to the page is not part of the console's latency.
    browser.find_element(By.ID, "estop").click()
    assert _wait(lambda: light.state == "estop", 5.0)
    safe_wall = time.time()
    clicked = browser.execute_script("return window.kbarena.estopClickWall")
    assert clicked is not None
    dt = safe_wall - clicked
    assert dt <= 0.3, f"light went safe {dt * 1000:.0f} ms after the click"
    assert light.output is None or light.output.intensity == 0.0
    WebDriverWait(browser, 10).until(lambda d: d.find_element(By.ID, "light-state").text == "estop")
    browser.save_screenshot(str(tmp_path / "console.png"))
    assert (tmp_path / "console.png").stat().st_size > 10_000

    # reset needs the confirmation: cancelling leaves the e-stop latched
    browser.find_element(By.ID, "reset").click()
    assert browser.execute_script("return document.getElementById('reset-dialog').open")
    browser.find_element(By.ID, "reset-cancel").click()
    time.sleep(0.5)
    assert light.state == "estop"
    browser.find_element(By.ID, "reset").click()
    browser.find_element(By.ID, "reset-confirm").click()
    assert _wait(lambda: light.state == "armed", 10), light.status().detail
    who = [e["who"] for e in demo.hub.events if e["text"].startswith(("estop", "reset"))]
    assert len(who) == 2 and all(w.startswith("operator@127.0.0.1") for w in who)
    assert _severe(browser) == []


def test_console_calibration_page_loads(browser, demo):
    browser.get(demo.server.url + "calibration")
    WebDriverWait(browser, 10).until(lambda d: "nominal" in d.find_element(By.ID, "files").text)
    assert _severe(browser) == []


def test_token_is_needed_in_the_browser(browser):
    cfg = load_config(DEFAULT_CONFIG)
    hub = ConsoleHub()
    srv = ConsoleServer(hub, cfg, camera_model(cfg), ConsoleConfig(port=0, token="k9-secret"))
    srv.start()
    stop = threading.Event()

    def feed():
        i = 0
        img = np.full((cfg.camera.height, cfg.camera.width, 3), 120, np.uint8)
        while not stop.is_set():
            hub.publish(Snapshot(img, time.time(), i * 0.1, i, None))
            i += 1
            time.sleep(0.05)
    th = threading.Thread(target=feed, daemon=True)
    th.start()
    try:
        browser.get(srv.url)
        assert "needs its token" in browser.find_element(By.TAG_NAME, "body").text
        assert browser.execute_script("return typeof window.kbarena") == "undefined"
        browser.get(srv.url + "?token=k9-secret")
        WebDriverWait(browser, 60).until(lambda d: d.execute_script("return window.kbarena.frames") >= 2)
        assert srv.refused >= 1
    finally:
        stop.set()
        th.join(2)
        srv.stop()
