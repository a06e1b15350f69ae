"""Writes docs/scene.png, the README's picture: `mirage view --html`'s scene, drawn by headless
Chromium (Debian's, through Playwright) once its meshes have streamed in.

    .venv/bin/python scripts/scene_picture.py [OUT.png]
"""

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--use-angle=swiftshader", "--disable-background-networking"]


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "scene.png"
    with tempfile.TemporaryDirectory() as folder:
        html = Path(folder) / "scene.html"
        subprocess.run([sys.executable, "-m", "mirage_drake", "view", "--duration", "0.1",
                        "--html", str(html)], check=True)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 960, "height": 540})
            page.set_default_timeout(240_000)
            page.goto(html.as_uri())
            time.sleep(30)  # The embedded meshes decode at the machine's pace.
            page.screenshot(path=str(out))
            browser.close()
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
