"""Open a page in headless Chromium and report what a reader would hit.

Talks the DevTools protocol over ``--remote-debugging-pipe`` (JSON messages separated
by NUL on file descriptors 3 and 4): no websocket client, no browser download; Debian's
``chromium`` package. :func:`inspect_page` returns the images that did not decode, the
internal links without a target, every request that was not the page itself or a
``data:`` URL, and the console errors and uncaught exceptions.
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-default-apps",
    "--mute-audio",
    "--remote-debugging-pipe",
)

#: runs in the page after load: every image decoded, every "#id" link has its target
CHECK_JS = """
(async () => {
  const imgs = Array.from(document.images);
  const bad = [];
  for (const [i, img] of imgs.entries()) {
    try { await img.decode(); } catch (e) { bad.push(i + ': ' + (img.alt || '?')); continue; }
    if (!(img.naturalWidth > 0 && img.naturalHeight > 0)) bad.push(i + ': ' + (img.alt || '?'));
  }
  const links = Array.from(document.querySelectorAll('a[href]'));
  const dangling = [];
  for (const a of links) {
    const h = a.getAttribute('href');
    if (h.startsWith('#')) {
      if (!document.getElementById(decodeURIComponent(h.slice(1)))) dangling.push(h);
    } else { dangling.push(h + ' (not internal)'); }
  }
  return JSON.stringify({images: imgs.length, bad_images: bad, links: links.length,
                         dangling: dangling});
})()
"""


def find_chromium() -> str | None:
    """The Chromium executable, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@dataclass
class PageReport:
    images: int = 0
    bad_images: list[str] = field(default_factory=list)
    links: int = 0
    dangling_links: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)  # every URL the page asked for
    console_errors: list[str] = field(default_factory=list)

    def fetched_elsewhere(self, page_url: str) -> list[str]:
        return [u for u in self.requests if u != page_url and not u.startswith("data:")]


class _Pipe:
    def __init__(self, exe: str, profile: str) -> None:
        r_cmd, w_cmd = os.pipe()  # we write commands -> chromium reads fd 3
        r_out, w_out = os.pipe()  # chromium writes fd 4 -> we read

        def to_3_and_4() -> None:  # in the child: move the pipe ends to fds 3 and 4
            a = fcntl.fcntl(r_cmd, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(w_out, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [exe, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
            pass_fds=(3, 4),
            preexec_fn=to_3_and_4,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(r_cmd)
        os.close(w_out)
        self.w, self.r = w_cmd, r_out
        self.buf = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> int:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        return self.next_id

    def _read(self, deadline: float) -> dict[str, Any] | None:
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.r], [], [], left)
            if not ready:
                return None
            chunk = os.read(self.r, 1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self.buf += chunk
        raw, self.buf = self.buf.split(b"\0", 1)
        return json.loads(raw)

    def call(
        self,
        method: str,
        params: dict | None = None,
        session: str | None = None,
        timeout: float = 30.0,
    ) -> dict[str, Any]:
        want = self.send(method, params, session)
        deadline = time.monotonic() + timeout
        while True:
            msg = self._read(deadline)
            if msg is None:
                raise TimeoutError(f"no answer to {method}")
            if msg.get("id") == want:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout: float = 30.0) -> dict[str, Any]:
        for i, ev in enumerate(self.events):
            if ev.get("method") == method:
                return self.events.pop(i)
        deadline = time.monotonic() + timeout
        while True:
            msg = self._read(deadline)
            if msg is None:
                raise TimeoutError(f"no {method} event")
            if msg.get("method") == method:
                self.events.append(msg)
                return msg
            self.events.append(msg)

    def close(self) -> None:
        try:
            self.send("Browser.close")
        except OSError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self.w)
        os.close(self.r)


def inspect_page(path: str | os.PathLike[str], exe: str | None = None) -> tuple[PageReport, str]:
    """Load ``path`` in headless Chromium; ``(report, page url)``."""
    exe = exe or find_chromium()
    if exe is None:
        raise FileNotFoundError("chromium not found")
    url = Path(path).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="fddflight-chromium-") as profile:
        pipe = _Pipe(exe, profile)
        try:
            targets = pipe.call("Target.getTargets")["targetInfos"]
            page = next(t for t in targets if t["type"] == "page")
            session = pipe.call(
                "Target.attachToTarget", {"targetId": page["targetId"], "flatten": True}
            )["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                pipe.call(f"{domain}.enable", session=session)
            pipe.events.clear()
            pipe.call("Page.navigate", {"url": url}, session=session)
            pipe.wait_event("Page.loadEventFired", timeout=60)
            res = pipe.call(
                "Runtime.evaluate",
                {"expression": CHECK_JS, "awaitPromise": True, "returnByValue": True},
                session=session,
                timeout=60,
            )
            checked = json.loads(res["result"]["value"])
            report = PageReport(
                images=checked["images"],
                bad_images=checked["bad_images"],
                links=checked["links"],
                dangling_links=checked["dangling"],
            )
            for ev in pipe.events:
                m, p = ev.get("method"), ev.get("params", {})
                if m == "Network.requestWillBeSent":
                    report.requests.append(p["request"]["url"])
                elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                    text = " ".join(
                        str(a.get("value", a.get("description", ""))) for a in p["args"]
                    )
                    report.console_errors.append(text)
                elif m == "Runtime.exceptionThrown":
                    report.console_errors.append(str(p["exceptionDetails"].get("text")))
                elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                    report.console_errors.append(str(p["entry"].get("text")))
        finally:
            pipe.close()
    return report, url
