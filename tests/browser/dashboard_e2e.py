#!/usr/bin/env python3
"""End-to-end test of the dashboard in headless Chromium (no Python packages needed).

Starts `navcam demo --dashboard 127.0.0.1:PORT` (the bundled recorded walk, a simulated Pepper
on loopback) with a config holding a dashboard token, starts chromedriver, and drives Chromium
through chromedriver's W3C WebDriver HTTP API:

1. the page loads, the live MJPEG view shows frames and they change, the frame number moves;
2. the page fits a phone screen (no horizontal scrolling, Stop visible);
3. clicking STOP reaches the simulated robot (its last action is a Stop, and it makes no
   move while stopped), and the page shows the operator stop;
4. Resume lets the walk go on; the demo's final JSON counts the operator's stop and the
   robot's stops.

Usage: dashboard_e2e.py --navcam BIN [--chromedriver PATH] [--chromium PATH]
                        [--screenshot docs/dashboard.png] [--phone-screenshot PNG]
                        [--speed X] [--extra-config TOML]
Prints what it measured; exits non-zero on the first failed check.
"""

import argparse
import base64
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

TOKEN = "browser-test-token"
ELEMENT = "element-6066-11e4-a52e-4f735466cecf"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http(method, url, body=None, headers=None, timeout=30):
    data = None if body is None else json.dumps(body).encode()
    h = {"Content-Type": "application/json"} if body is not None else {}
    h.update(headers or {})
    req = urllib.request.Request(url, data=data, method=method, headers=h)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def wait_for(what, pred, timeout, interval=0.05):
    end = time.time() + timeout
    while time.time() < end:
        v = pred()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for: {what}")


class WebDriver:
    def __init__(self, base, chromium):
        self.base = base
        caps = {
            "capabilities": {
                "alwaysMatch": {
                    "browserName": "chrome",
                    # The MJPEG stream never finishes loading: do not wait for it.
                    "pageLoadStrategy": "eager",
                    "goog:chromeOptions": {
                        "binary": chromium,
                        "args": [
                            "--headless=new",
                            "--no-sandbox",
                            "--disable-gpu",
                            "--disable-dev-shm-usage",
                            "--window-size=1280,860",
                        ],
                    },
                }
            }
        }
        code, body = http("POST", base + "/session", caps, timeout=60)
        if code != 200:
            raise RuntimeError(f"chromedriver refused the session: {body[:500]!r}")
        self.sid = json.loads(body)["value"]["sessionId"]

    def cmd(self, method, path, body=None):
        code, raw = http(method, f"{self.base}/session/{self.sid}{path}", body)
        v = json.loads(raw)["value"] if raw else None
        if code != 200:
            raise RuntimeError(f"webdriver {method} {path}: {code} {v}")
        return v

    def get(self, url):
        self.cmd("POST", "/url", {"url": url})

    def js(self, script, *args):
        return self.cmd("POST", "/execute/sync", {"script": script, "args": list(args)})

    def find(self, css):
        return self.cmd("POST", "/element", {"using": "css selector", "value": css})[ELEMENT]

    def click(self, css):
        self.cmd("POST", f"/element/{self.find(css)}/click", {})

    def text(self, css):
        return self.cmd("GET", f"/element/{self.find(css)}/text")

    def element_png(self, css):
        return base64.b64decode(self.cmd("GET", f"/element/{self.find(css)}/screenshot"))

    def png(self):
        return base64.b64decode(self.cmd("GET", "/screenshot"))

    def resize(self, w, h):
        self.cmd("POST", "/window/rect", {"width": w, "height": h})

    def quit(self):
        try:
            self.cmd("DELETE", "")
        except Exception:
            pass


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--navcam", required=True)
    ap.add_argument("--chromedriver", default="chromedriver")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--screenshot", help="write a screenshot of the page here")
    ap.add_argument("--phone-screenshot", help="write a phone-sized screenshot here")
    ap.add_argument("--speed", default="1", help="the demo robot's speed factor")
    ap.add_argument("--extra-config", default="", help="TOML appended to the demo's config")
    a = ap.parse_args()

    tmp = tempfile.mkdtemp(prefix="navcam-browser-")
    cfg = os.path.join(tmp, "navcam.toml")
    with open(cfg, "w") as f:
        f.write(f'[dashboard]\ntoken = "{TOKEN}"\n{a.extra_config}\n')
    port = free_port()
    dash = f"http://127.0.0.1:{port}"
    err_path = os.path.join(tmp, "demo.err")
    demo = subprocess.Popen(
        [a.navcam, "demo", "--quiet", "--speed", a.speed, "--config", cfg,
         "--out", os.path.join(tmp, "demo"), "--dashboard", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=open(err_path, "w"), text=True)
    cd_port = free_port()
    driver_proc = subprocess.Popen(
        [a.chromedriver, f"--port={cd_port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wd = None
    try:
        def status():
            code, body = http("GET", dash + "/status.json", timeout=5)
            return json.loads(body) if code == 200 else None

        def try_status():
            try:
                return status()
            except OSError:
                return None

        wait_for("the demo's dashboard", try_status, 60)
        wait_for("chromedriver", lambda: _up(f"http://127.0.0.1:{cd_port}/status"), 30)
        wd = WebDriver(f"http://127.0.0.1:{cd_port}", a.chromium)

        # 1. The page, with live frames.
        t0 = time.time()
        wd.get(f"{dash}/?token={TOKEN}")
        wait_for("the page's first status", lambda: wd.text("#conn") == "live", 20)
        wait_for("a frame in the live view",
                 lambda: wd.js("return document.getElementById('stream').naturalWidth") > 0, 30)
        print(f"page live with a frame after {time.time() - t0:.2f} s")
        seq0 = int(wait_for("a frame number", lambda: wd.text("#seq").strip("-"), 20))
        shot0 = wd.element_png("#stream")
        seq1 = int(wait_for("the frame number to change",
                            lambda: int(wd.text("#seq")) > seq0 and wd.text("#seq"), 30))
        changed = wait_for("the live picture to change",
                           lambda: wd.element_png("#stream") != shot0, 30)
        assert changed
        print(f"frames update: #{seq0} -> #{seq1}, the picture changed")
        assert wd.text("#decision") not in ("", "-"), "no decision shown"
        assert wd.text("#reason") not in ("", "-"), "no reason shown"
        timings = wd.text("#timings")
        assert "stereo" in timings and "end to end" in timings, timings
        if a.screenshot:
            with open(a.screenshot, "wb") as f:
                f.write(wd.png())
            print(f"screenshot written to {a.screenshot}")

        # 2. A phone screen (390 x 844 CSS pixels, an iPhone 12-ish viewport).
        wd.resize(390, 844)
        time.sleep(0.3)
        overflow = wd.js("return document.documentElement.scrollWidth - window.innerWidth")
        assert overflow <= 0, f"page is {overflow} px wider than a phone"
        stop_w = wd.js("return document.getElementById('stop').getBoundingClientRect().width")
        assert stop_w >= 150, f"Stop button only {stop_w} px wide on a phone"
        print(f"phone layout: no horizontal overflow, Stop button {stop_w:.0f} px wide")
        if a.phone_screenshot:
            with open(a.phone_screenshot, "wb") as f:
                f.write(wd.png())
        wd.resize(1280, 860)

        # 3. STOP reaches the robot.
        before = status()
        t_click = time.time()
        wd.click("#stop")

        def robot_stopped():
            s = status()
            return s if s["extra"]["sim_robot"]["last"] == "stopped" and s["agent"]["paused"] else None

        held = wait_for("the simulated robot to stop", robot_stopped, 10, interval=0.01)
        latency = time.time() - t_click
        print(f"STOP clicked -> simulated robot stopped and agent holding, seen after "
              f"{latency * 1000:.0f} ms (status polled every 10 ms)")
        assert held["extra"]["sim_robot"]["stops"] > before["extra"]["sim_robot"]["stops"], \
            (before["extra"], held["extra"])
        wait_for("the page to show the operator stop",
                 lambda: wd.js("return !document.getElementById('paused').classList.contains('hidden')"), 5)
        assert "sent" in wd.text("#msg"), wd.text("#msg")
        time.sleep(1.0)
        later = status()
        assert later["extra"]["sim_robot"]["moves"] == held["extra"]["sim_robot"]["moves"], \
            "the robot moved while stopped"
        assert later["extra"]["sim_robot"]["last"] == "stopped"
        print(f"held for 1 s: robot moves stayed at {later['extra']['sim_robot']['moves']}")

        # A wrong token is refused, and says so on the page.
        wd.js("document.getElementById('token').value = 'wrong'")
        wd.click("#resume")
        wait_for("the refusal", lambda: "401" in wd.text("#msg"), 5)
        assert status()["agent"]["paused"], "a wrong token resumed the robot"
        wd.js(f"document.getElementById('token').value = '{TOKEN}'")

        # 4. Resume: the walk goes on to its end.
        wd.click("#resume")
        wait_for("the page to show running",
                 lambda: wd.js("return document.getElementById('paused').classList.contains('hidden')"), 5)
        wait_for("a move after resume",
                 lambda: status()["extra"]["sim_robot"]["moves"] > held["extra"]["sim_robot"]["moves"], 30)
        print("resumed: the robot moves again")
        wd.quit()
        wd = None
        # End the demo now (SIGINT stops the robot and prints the totals).
        demo.send_signal(signal.SIGINT)
        out, _ = demo.communicate(timeout=60)
        final = json.loads(out.strip().splitlines()[-1])
        print("demo totals:", json.dumps({k: final[k] for k in
              ("frames", "operator_stops", "operator_resumes", "robot_moves", "robot_stops")}))
        assert final["operator_stops"] == 1, final
        assert final["operator_resumes"] == 1, final
        assert final["robot_stops"] >= 1, final
        print("browser test passed")
        return 0
    except Exception:
        with open(err_path) as f:
            sys.stderr.write("navcam demo's log:\n" + "".join(f.readlines()[-30:]))
        raise
    finally:
        if wd is not None:
            wd.quit()
        driver_proc.terminate()
        if demo.poll() is None:
            demo.kill()
        subprocess.run(["rm", "-rf", tmp])


def _up(url):
    try:
        return http("GET", url, timeout=2)[0] == 200
    except OSError:
        return False


if __name__ == "__main__":
    sys.exit(main())
