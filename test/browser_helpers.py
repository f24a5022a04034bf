"""Headless Chromium (Debian's package) driven by selenium + Debian's chromedriver, for the
viewer's browser tests and the README screenshot.

The page's scene is read through viser's own end-to-end hooks (``window.__viserSceneTree``:
the scene nodes the client holds; ``window.__viserMutable.nodeRefFromName``: their three.js
objects), so a test sees what the browser received and renders, not what the server sent.

``python test/browser_helpers.py URL OUT.png [--wait-node NAME]`` saves a screenshot.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
# The machine's rules for a headless Chromium (no GPU: WebGL runs on SwiftShader).
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
HOW_TO_GET = "apt-get install chromium chromium-driver (Debian's packages; .ci/run does it)"


def missing_browser() -> str | None:
    """Why the browser tests cannot run here (``None`` if they can)."""
    for path in (CHROMIUM, CHROMEDRIVER):
        if not Path(path).exists():
            return f"{path} not found: {HOW_TO_GET}"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium not installed: pip install -r requirements-dev.txt"
    return None


class Browser:
    """One headless Chromium with a fresh profile; close it with :meth:`quit`."""

    def __init__(self, width: int = 1000, height: int = 700) -> None:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        self.profile = tempfile.mkdtemp(prefix="viewer_chromium_")
        opts = webdriver.ChromeOptions()
        opts.binary_location = CHROMIUM
        for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={self.profile}"):
            opts.add_argument(flag)
        opts.add_argument(f"--window-size={width},{height}")
        self.driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
        self.driver.set_script_timeout(120)  # SwiftShader on a loaded 2-core machine

    def js(self, script: str, *args: Any) -> Any:
        return self.driver.execute_script(script, *args)

    def open(self, url: str) -> None:
        self.driver.get(url)

    def wait_for(self, script: str, timeout: float, what: str, step: float = 0.5) -> Any:
        """Poll ``script`` (a JS expression's body returning a value) until truthy."""
        t0 = time.monotonic()
        last: Any = None
        while time.monotonic() - t0 < timeout:
            try:
                last = self.js(script)
            except Exception as exc:  # page still loading
                last = exc
            if last and not isinstance(last, Exception):
                return last
            time.sleep(step)
        raise TimeoutError(f"browser: {what} not seen within {timeout} s (last: {last!r})")

    def dismiss_notifications(self) -> None:
        """Close viser's toasts (e.g. "Software WebGL rendering detected": no GPU here)."""
        self.js(
            "document.querySelectorAll('.mantine-Notification-closeButton')"
            ".forEach(b => b.click());"
        )

    def scene_nodes(self) -> dict[str, dict[str, Any]]:
        """Scene node name -> {type, visible, n_points} as the page holds them."""
        return self.js(
            """
            const st = window.__viserSceneTree ? window.__viserSceneTree.getState() : null;
            if (!st) return null;
            const out = {};
            for (const [name, node] of Object.entries(st)) {
              if (!node || !node.message) continue;
              const m = node.message, p = m.props || {};
              const pts = p.points;
              out[name] = {
                type: m.type,
                visible: node.visibility === undefined ? null : node.visibility,
                n_points: pts ? (pts.length !== undefined ? pts.length : pts.byteLength) : null,
              };
            }
            return out;
            """
        )

    def world_matrix(self, name: str) -> list[float] | None:
        """The three.js world matrix of a scene node (as rendered)."""
        return self.js(
            """
            const m = window.__viserMutable;
            const o = m && m.nodeRefFromName ? m.nodeRefFromName[arguments[0]] : null;
            if (!o) return null;
            o.updateWorldMatrix(true, false);
            return Array.from(o.matrixWorld.elements);
            """,
            name,
        )

    def slider(self, label: str) -> Any:
        """The thumb of the viser slider labelled ``label``."""
        from selenium.webdriver.common.by import By

        for row in self.driver.find_elements(
            By.XPATH, f"//*[text()='{label}']/ancestor::*[.//*[@role='slider']][1]"
        ):
            thumbs = row.find_elements(By.CSS_SELECTOR, "[role='slider']")
            if thumbs:
                return thumbs[0]
        raise LookupError(f"no slider labelled {label!r}")

    def press(self, element: Any, *keys: str) -> None:
        element.click()
        element.send_keys(*keys)

    def screenshot(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.driver.save_screenshot(str(path))
        return path

    def quit(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="screenshot of a viewer page")
    p.add_argument("url")
    p.add_argument("out", type=Path)
    p.add_argument("--wait-node", default="/robot/torso_box")
    p.add_argument("--settle", type=float, default=4.0, help="seconds to let it render")
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=900)
    args = p.parse_args(argv)
    why = missing_browser()
    if why:
        print(why, file=sys.stderr)
        return 1
    b = Browser(args.width, args.height)
    try:
        b.open(args.url)
        b.wait_for(
            f"const s = window.__viserSceneTree && window.__viserSceneTree.getState();"
            f" return !!(s && s[{args.wait_node!r}]);",
            60,
            args.wait_node,
        )
        time.sleep(args.settle)
        b.dismiss_notifications()
        time.sleep(0.5)
        print(b.screenshot(args.out))
    finally:
        b.quit()
    return 0


if __name__ == "__main__":
    sys.exit(main())
