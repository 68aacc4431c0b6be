"""The dashboard in a real headless Chromium: ``live --serve`` as a user starts it, watched as a user would.

Needs Debian's ``chromium`` and the ``playwright`` package (``.ci/run``
installs both); skipped with the reason when either is missing.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.core.joints import JOINT_NAMES, REST_POSTURE
from mirror_imitation.experiment.tracking import line_fit

pytestmark = pytest.mark.e2e

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SCREENSHOT_COPY = "MIRROR_IMITATION_SCREENSHOT"
"""If set, the test also copies its screenshot to this path (the README's picture is made so)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_line(proc: subprocess.Popen, needle: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        seen.append(line)
        if needle in line:
            return line
    raise AssertionError(f"{needle!r} not printed within {timeout} s; stderr: {''.join(seen)}")


def _serve(tmp_path, extra: list[str]):
    if CHROMIUM is None:
        pytest.skip("no chromium on this machine: apt-get install -y chromium (see .ci/run)")
    pytest.importorskip("playwright.sync_api", reason="the playwright package is missing: pip install playwright")
    pytest.importorskip("starlette", reason="the live extra is missing: pip install -e '.[live]'")
    port = _free_port()
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "mirror_imitation.cli", "live", "--serve", "--port", str(port), "--out", str(out)]
    argv += extra
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        line = _wait_for_line(proc, "dashboard: http://127.0.0.1:", timeout=60)
        yield proc, line.split("dashboard: ", 1)[1].strip(), out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


@pytest.fixture
def served(tmp_path):
    extra = ["--encoder", "pixels:16", "--t", "60", "--n-test", "2", "--no-showcase", "--joint-speed", "60"]
    yield from _serve(tmp_path, [*extra, "--hold", "0.5"])


@pytest.fixture
def followable(tmp_path):
    """The dashboard's phase 2 from the memory of a batch run of the ``imitate`` preset (t = 200): the same
    image gives the same answer in both paths, so what the imitator answers is the batch run's."""
    batch = tmp_path / "batch"
    argv = [
        sys.executable,
        "-m",
        "mirror_imitation.cli",
        "run",
        "--preset",
        "imitate",
        "--t",
        "200",
        "--encoder",
        "pixels:32",
    ]
    argv += ["--n-test", "2"]
    subprocess.run([*argv, "--out", str(batch), "--no-progress", "-q"], check=True, timeout=900)
    extra = ["--preset", "imitate", "--t", "200", "--encoder", "pixels:32", "--memory", str(batch / "memory.npz")]
    extra += ["--n-test", "50"]
    extra.append("--no-showcase")
    yield from _serve(tmp_path, [*extra, "--joint-speed", "90", "--hold", "2"])


@pytest.fixture
def drivable(tmp_path):
    extra = ["--preset", "imitate", "--t", "60", "--n-test", "4", "--no-showcase", "--joint-speed", "90"]
    yield from _serve(tmp_path, [*extra, "--hold", "0.5"])


def test_the_dashboard_shows_the_robot_learning(served, tmp_path) -> None:
    from playwright.sync_api import sync_playwright

    proc, url, out = served
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1100, "height": 980})
        page.goto(url)
        page.wait_for_function("Number(document.getElementById('pairs').textContent) > 0", timeout=30_000)
        first = int(page.inner_text("#pairs"))
        # More pairs arrive while phase 1 runs (under load the browser may start after phase 1 has its 60).
        page.wait_for_function(
            f"Number(document.getElementById('pairs').textContent) > Math.min({first}, 59)", timeout=30_000
        )
        page.wait_for_function(
            "document.getElementById('img-mirror').src.startsWith('data:image/jpeg')", timeout=10_000
        )
        assert page.evaluate("document.getElementById('img-mirror').naturalWidth") == 224
        assert int(page.get_attribute("#latent", "data-points")) > 0
        red = page.evaluate(
            """() => { const c = document.getElementById('latent'), d = c.getContext('2d')
                   .getImageData(0, 0, c.width, c.height).data; let n = 0;
                   for (let i = 0; i < d.length; i += 4) if (d[i] > 180 && d[i + 1] < 80 && d[i + 2] < 80) n++;
                   return n; }"""
        )
        assert red > 20, "the latent plot shows no kept (red) points"
        # A second tab and a reload both get the whole story, not just what comes next.
        other = browser.new_page()
        other.goto(url)
        other.wait_for_function("Number(document.getElementById('latent').dataset.points) > 0", timeout=10_000)
        page.reload()
        page.wait_for_function(f"Number(document.getElementById('latent').dataset.points) >= {first}", timeout=10_000)
        # Phase 2: the twin moves, the imitator follows and the running NMAE appears.
        page.wait_for_function("document.getElementById('nmae').textContent.endsWith('%')", timeout=60_000)
        page.wait_for_function("document.getElementById('status').textContent.startsWith('done')", timeout=60_000)
        assert page.evaluate("document.getElementById('img-twin').src.startsWith('data:image/jpeg')")
        rows = page.eval_on_selector_all("#agents tbody tr", "rows => rows.map(r => r.cells[0].textContent)")
        assert {"perception", "association", "mirror-camera", "learner-body"} <= set(rows)
        assert page.inner_text("#errors") == ""
        shot = tmp_path / "live-dashboard.png"
        page.screenshot(path=str(shot), full_page=True)
        browser.close()
    assert shot.stat().st_size > 10_000
    # Ctrl-C stops the server cleanly; the results folder is whole.
    proc.send_signal(signal.SIGINT)
    assert proc.wait(20) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["pairs"] == 60 and metrics["live"]["status"] == "done" and metrics["live"]["complete"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", int(url.rsplit(":", 1)[1].strip("/"))))


def _post(url: str, body: bytes, headers: dict[str, str]) -> tuple[int, str]:
    request = urllib.request.Request(url, data=body, headers=headers, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return response.status, response.read().decode()
    except urllib.error.HTTPError as err:
        return err.code, err.read().decode()


def _posture(page, robot: str) -> list[float]:
    return json.loads(page.evaluate(f"document.body.dataset.{robot}"))


L_ELBOW = 8
"""The imitator's left elbow: with the mirror it imitates the twin's right elbow (index 3)."""
REST = dict(zip(JOINT_NAMES, REST_POSTURE.tolist(), strict=True))


def _settled(page, degrees: dict[str, float], joint: int = L_ELBOW, still_s: float = 1.5) -> float:
    """Set the twin's joints from the page; the imitator's ``joint`` once it has held still for ``still_s``.

    Under load a frame of the twin's new posture takes a while to reach the imitator's goal, so after the
    twin arrived the imitator's stillness counts only once it has started to move, or after 2 s if it does
    not move (at most 45 s in all).
    """
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    before = _posture(page, "imitator")[joint]
    page.evaluate(f"send({{cmd: 'joints', degrees: {json.dumps(degrees)}}})")
    checks = " && ".join(
        f"Math.abs(JSON.parse(document.body.dataset.twin)[{JOINT_NAMES.index(n)}] - {v}) < 0.5"
        for n, v in degrees.items()
    )
    page.wait_for_function(checks, timeout=30_000)
    try:
        page.wait_for_function(
            f"Math.abs(JSON.parse(document.body.dataset.imitator)[{joint}] - {before}) > 0.2", timeout=2000
        )
    except PlaywrightTimeout:
        pass  # the imitator's answer for the new posture is where it stands
    last, since, deadline = None, time.monotonic(), time.monotonic() + 45
    while time.monotonic() < deadline:
        now = _posture(page, "imitator")[joint]
        if last is None or abs(now - last) > 0.2:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= still_s:
            break
        page.wait_for_timeout(200)
    return float(last)


def test_the_user_drives_the_twin_and_sees_why_the_imitator_answers(drivable, tmp_path) -> None:
    from playwright.sync_api import sync_playwright

    proc, url, out = drivable
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 1400})
        page.goto(url)
        token = page.evaluate("CONTROLS.token")
        # Forged commands: without the token (even from the page itself), from another origin, another Host name.
        assert (
            page.evaluate("fetch('command', {method: 'POST', body: '{\"cmd\": \"random\"}'}).then(r => r.status)")
            == 403
        )
        status, text = _post(url + "command", b'{"cmd": "random"}', {"Origin": "http://evil.example"})
        assert status == 403 and text.startswith("error: ") and text.count("\n") == 0
        status, _ = _post(
            url + "command", b'{"cmd": "random"}', {"X-Dashboard-Token": token, "Origin": "http://evil.example"}
        )
        assert status == 403
        status, text = _post(
            url + "command", b'{"cmd": "random"}', {"Host": "evil.example:80", "X-Dashboard-Token": token}
        )
        assert status == 400 and "--host" in text
        # Phase 2: the controls come alive; a value beyond the paper's range is clamped and shown clamped.
        page.wait_for_function("!document.getElementById('drive').disabled", timeout=90_000)
        answer = page.evaluate("send({cmd: 'joints', degrees: {r_shoulder_roll: 999}})")
        assert answer["clamped"] == ["r_shoulder_roll"] and answer["degrees"]["r_shoulder_roll"] == pytest.approx(160.8)
        assert page.get_attribute("#value-r_shoulder_roll", "class") == "clamped"
        assert page.inner_text("#value-r_shoulder_roll") == "160.8"
        status, text = _post(
            url + "command", b'{"cmd": "dance"}', {"X-Dashboard-Token": token, "Origin": url.rstrip("/")}
        )
        assert status == 400 and "unknown command" in text
        status, _ = _post(url + "command", b"[" * 5000, {"X-Dashboard-Token": token, "Origin": url.rstrip("/")})
        assert status == 413
        # Drag the twin's right elbow to the top of its range.
        page.wait_for_function("document.body.dataset.imitator !== undefined", timeout=10_000)
        page.wait_for_timeout(1500)
        imitator_before = _posture(page, "imitator")
        box = page.locator("#slider-r_elbow").bounding_box()
        y = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + box["width"] * 0.3, y)
        page.mouse.down()
        page.mouse.move(box["x"] + box["width"] * 0.99, y, steps=12)
        page.mouse.up()
        wanted = float(page.input_value("#slider-r_elbow"))
        assert wanted > 95
        page.wait_for_function(f"Math.abs(JSON.parse(document.body.dataset.twin)[3] - {wanted}) < 0.5", timeout=10_000)
        assert _posture(page, "twin")[3] == pytest.approx(wanted, abs=0.5)  # read from the board
        # The imitator follows what it sees (per arm, the twin's right arm is its left one: a mirror).
        page.wait_for_function(
            f"JSON.parse(document.body.dataset.imitator).some((a, i) => Math.abs(a - {imitator_before}[i]) > 1)",
            timeout=30_000,
        )
        # Why: the top pairs with thumbnails of their frames; their weights sum to at most 1.
        page.wait_for_function("Number(document.getElementById('why').dataset.shown) > 0", timeout=10_000)
        blocks = page.eval_on_selector_all(
            "#why .block", "bs => bs.map(b => [...b.querySelectorAll('.pair')].map(c => Number(c.dataset.weight)))"
        )
        assert len(blocks) == 2  # imitate associates each arm on its own: one set of pairs per arm
        for weights in blocks:
            assert weights and all(w >= 0 for w in weights) and 0 < sum(weights) <= 1 + 1e-9
        thumbs = page.eval_on_selector_all("#why .pair img", "imgs => imgs.map(i => i.src.slice(0, 15))")
        assert thumbs and all(t == "data:image/jpeg" for t in thumbs)
        assert "entropy" in page.inner_text("#why")
        assert int(page.get_attribute("#plot-error", "data-points")) > 10
        page.wait_for_timeout(1000)
        shot = tmp_path / "live-dashboard.png"
        page.screenshot(path=str(shot), full_page=True)
        # Hand the twin back: the test postures go on and the run ends.
        page.click("#release")
        page.wait_for_function("document.getElementById('status').textContent.startsWith('done')", timeout=90_000)
        assert page.inner_text("#errors") == ""
        browser.close()
    assert shot.stat().st_size > 10_000
    if os.environ.get(SCREENSHOT_COPY):
        shutil.copyfile(shot, Path(os.environ[SCREENSHOT_COPY]))
    proc.send_signal(signal.SIGINT)
    assert proc.wait(20) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["live"]["status"] == "done" and metrics["live"]["complete"] and metrics["n_postures"] == 4
    assert (out / "thumbnails.npz").is_file()


def test_the_imitator_follows_an_elbow_dragged_on_the_page(followable) -> None:
    from playwright.sync_api import sync_playwright

    proc, url, out = followable
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 1400})
        page.goto(url)
        page.wait_for_function("!document.getElementById('drive').disabled", timeout=90_000)
        page.wait_for_function("document.body.dataset.imitator !== undefined", timeout=30_000)
        # From rest, the twin's right elbow to three settings: the imitator's left elbow (a mirror) follows.
        _settled(page, REST)
        elbows = [30.0, 70.0, 105.0]
        followed = [_settled(page, {"r_elbow": v}) for v in elbows]
        slope, _ = line_fit(np.array(elbows), np.array(followed))
        assert bool(np.all(np.diff(followed) > 0)) or slope > 0.5, (elbows, followed, slope)
        assert page.inner_text("#errors") == ""
        browser.close()
