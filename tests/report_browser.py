"""Open a report in headless Chromium (Debian's ``chromium`` package) and check that the
page loads and every image decodes: the page's own check script (``report_html``) marks
``<body data-images=N data-images-ok=K>`` on load; the folder is served on 127.0.0.1."""
from __future__ import annotations

import functools
import http.server
import re
import shutil
import subprocess
import tempfile
import threading

import pytest

CHROMIUM = next((shutil.which(c) for c in ("chromium", "chromium-browser", "google-chrome") if shutil.which(c)), None)


def check_page(folder, page="index.html"):
    """Assert that ``folder/page`` loads with every image; returns the image count. Skips
    (with the reason) where no Chromium is installed."""
    if CHROMIUM is None:
        pytest.skip("headless Chromium not installed (Debian: apt-get install chromium)")
    handler = functools.partial(_Quiet, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/{page}"
        with tempfile.TemporaryDirectory() as profile:
            r = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                                "--no-first-run", "--disable-background-networking",
                                "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
                                "--virtual-time-budget=10000", "--dump-dom", url],
                               capture_output=True, text=True, timeout=180)
    finally:
        server.shutdown()
        server.server_close()
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r'<body[^>]*data-images="(\d+)"[^>]*data-images-ok="(\d+)"', r.stdout)
    assert m, "the page's load check did not run: " + r.stdout[:500]
    total, ok = int(m.group(1)), int(m.group(2))
    assert total > 0 and ok == total, f"{total - ok} of {total} images did not load"
    assert not re.search(r'class="[^"]*\bbroken\b', r.stdout)
    return total


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass
