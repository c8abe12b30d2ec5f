"""The viewer's live page: the newest frame and the mission's status over HTTP, on 127.0.0.1 by default.

``/`` is a page that refreshes the picture (``/frame.jpg``) and the status
(``/status``, JSON) four times a second; ``/stream`` is the picture as MJPEG
for other clients.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Protocol

logger = logging.getLogger(__name__)


class FrameSource(Protocol):
    def jpeg(self) -> bytes: ...

    def status_json(self) -> dict[str, Any]: ...


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>nxt-gridnav</title>
<style>body{background:#1e1e1e;color:#ddd;font-family:sans-serif;margin:12px}
img{max-width:100%;image-rendering:pixelated}</style></head>
<body><h3>nxt-gridnav: live map</h3><div id="status">waiting for the mission...</div>
<img id="map" src="/frame.jpg" alt="map">
<script>
let n = 0;
function tick() {
  const img = new Image();
  img.onload = () => { document.getElementById('map').src = img.src; };
  img.src = '/frame.jpg?n=' + (n++);
  fetch('/status').then(r => r.json()).then(s => {
    document.getElementById('status').textContent =
      `t ${s.t_s.toFixed(1)} s, cell (${s.cell}), moves ${s.moves}, scans ${s.scans}, ` +
      `replans ${s.replans}` + (s.outcome ? `, ${s.outcome}` : `, ${s.state}`);
  }).catch(() => {});
}
setInterval(tick, 250);
</script></body></html>
"""


def serve_live_page(viewer: FrameSource, host: str, port: int) -> ThreadingHTTPServer:
    """Serve the page for ``viewer`` on ``host:port`` from a thread of its own; shut it down when done."""
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, fmt: str, *args: Any) -> None:  # quiet: one line per request
            logger.debug("http: " + fmt, *args)

        def _send(self, body: bytes, content_type: str) -> None:
            self.send_response(200)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802 - the http.server API
            path = self.path.split("?", 1)[0]
            if path == "/":
                self._send(PAGE.encode(), "text/html; charset=utf-8")
            elif path == "/frame.jpg":
                self._send(viewer.jpeg(), "image/jpeg")
            elif path == "/status":
                self._send(json.dumps(viewer.status_json()).encode(), "application/json")
            elif path == "/stream":
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                try:
                    while True:
                        jpeg = viewer.jpeg()
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n"
                                         + f"Content-Length: {len(jpeg)}\r\n\r\n".encode()
                                         + jpeg + b"\r\n")
                        time.sleep(0.1)
                except (BrokenPipeError, ConnectionResetError):
                    return
            else:
                self.send_error(404)

    server = ThreadingHTTPServer((host, port), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="http", daemon=True).start()
    return server
