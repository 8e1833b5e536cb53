"""Headless Chromium for the report tests (selenium with the system chromedriver)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

#: (name, width, height) of the screenshots: a laptop and a phone
SIZES = (("laptop", 1366, 900), ("phone", 390, 844))


def chromium_or_skip():
    """Paths of chromium and chromedriver; skips when absent, fails in CI (CI=true)."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if browser and driver:
        return browser, driver
    message = "chromium and chromedriver are not installed (.ci/run installs them)"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(message + ", and CI=true: the browser test must run in CI")
    pytest.skip(message)


def open_page(path: Path, width: int, height: int):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    browser, driver = chromium_or_skip()
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(arg)
    options.add_argument(f"--window-size={width},{height}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    chrome = webdriver.Chrome(service=Service(executable_path=driver), options=options)
    # a window cannot be narrower than about 500 px: emulate the phone's viewport
    chrome.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": width < 600},
    )
    chrome.get(path.resolve().as_uri())
    return chrome


def inspect(path: Path, shots: Path | None = None) -> dict:
    """Load ``path`` at each of ``SIZES``: console errors, each figure's <svg> box, the
    key tables' cells' right edges, screenshots."""
    found: dict = {"errors": [], "boxes": {}, "shots": [], "overflow": {}, "cells": {}}
    for name, width, height in SIZES:
        chrome = open_page(path, width, height)
        try:
            found["errors"] += [
                e for e in chrome.get_log("browser") if e.get("level") in ("SEVERE", "ERROR")
            ]
            found["boxes"][name] = chrome.execute_script(
                "return Array.from(document.querySelectorAll('figure > svg')).map(s => {"
                "const r = s.getBoundingClientRect(); return [r.width, r.height];})"
            )
            # the key tables' cells: each must end inside the window (readable as is)
            found["cells"][name] = chrome.execute_script(
                "return Array.from(document.querySelectorAll('table.cards td')).map("
                "c => c.getBoundingClientRect().right)"
            )
            # a page wider than the window scrolls sideways: unreadable on a phone
            found["overflow"][name] = chrome.execute_script(
                "return document.documentElement.scrollWidth - window.innerWidth"
            )
            if shots is not None:
                shots.mkdir(parents=True, exist_ok=True)
                full = chrome.execute_script("return document.body.scrollHeight")
                chrome.execute_cdp_cmd(
                    "Emulation.setDeviceMetricsOverride",
                    {
                        "width": width,
                        "height": min(int(full) + 50, 16000),
                        "deviceScaleFactor": 1,
                        "mobile": width < 600,
                    },
                )
                target = shots / f"{path.parent.name}_{name}.png"
                chrome.save_screenshot(str(target))
                found["shots"].append(target)
        finally:
            chrome.quit()
    return found
