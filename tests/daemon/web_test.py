#!/usr/bin/python3
"""Drives headless Chromium (python3-selenium) to umbrad's web view and checks
that the page renders: the camera panel, the frame and map images loaded
(naturalWidth > 0), at least one event that arrived by Server-Sent Events
while the replay runs, and no request leaving the daemon's origin.

usage: web_test.py URL CAMERA CHROMIUM CHROMEDRIVER PROFILE_DIR
Exit 0 when every check passes; 1 with the reason on stderr."""
import os
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.options import Options
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By


def main():
    url, camera, chromium, chromedriver, profile = sys.argv[1:6]
    opts = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--no-first-run", "--user-data-dir=" + profile):
        opts.add_argument(arg)
    opts.binary_location = chromium
    driver = webdriver.Chrome(service=Service(chromedriver), options=opts)
    try:
        driver.get(url)
        # (scaled like the test's own waits: the sanitizer build runs slower)
        deadline = time.time() + 40 * float(os.environ.get("UMBRA_TEST_TIME_SCALE", "1"))
        state = {}
        while time.time() < deadline:
            state = driver.execute_script("""
                const cam = document.querySelector('section.camera[data-camera="' + arguments[0] + '"]');
                const img = (cls) => cam ? cam.querySelector('img.' + cls) : null;
                const w = (i) => i && i.complete ? i.naturalWidth : 0;
                return {
                  panel: !!cam,
                  frame_width: w(img('frame')),
                  diff_width: w(img('diff')),
                  live_events: document.querySelectorAll('#events li.live').length,
                  status: cam ? cam.querySelector('.status').textContent : '',
                  foreign: performance.getEntriesByType('resource').map(e => e.name)
                             .filter(n => !n.startsWith(location.origin)),
                };""", camera)
            if state["panel"] and state["frame_width"] > 0 and state["diff_width"] > 0 and state["live_events"] > 0:
                break
            time.sleep(0.25)
        print("page state:", state)
        problems = []
        if not state.get("panel"):
            problems.append("no camera panel for " + camera)
        if not state.get("frame_width"):
            problems.append("the frame image did not load")
        if not state.get("diff_width"):
            problems.append("the map image did not load")
        if not state.get("live_events"):
            problems.append("no event arrived by SSE")
        if "fps" not in state.get("status", ""):
            problems.append("no status line")
        if state.get("foreign"):
            problems.append("requests outside the daemon: %s" % state["foreign"])
        if problems:
            print("FAILED: " + "; ".join(problems), file=sys.stderr)
            return 1
        return 0
    finally:
        driver.quit()


if __name__ == "__main__":
    sys.exit(main())
