"""`dynsurf play --host ::1`: the printed address must be a URL a browser (or urllib) opens."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import urllib.request

import pytest

from tests.view import test_render_probes as probes

pytestmark = pytest.mark.slow

idle_walk = probes.idle_walk


def _has_ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _has_ipv6_loopback(), reason="no IPv6 loopback here")
def test_play_on_ipv6_prints_a_url_that_opens(idle_walk):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "dynsurf.cli", "play", str(idle_walk), "--host", "::1",
         "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        m = re.search(r"open (\S+) in a browser", first)
        assert m, first
        url = m[1]
        assert re.fullmatch(r"http://\[::1\]:\d+", url), url  # was http://::1:PORT
        with urllib.request.urlopen(url + "/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
