"""The viewer's live page, the operator's page: the newest frame, every robot's status and,
with ``--control``, the controls, over HTTP on 127.0.0.1 by default.

``/`` is the page: the picture (``/frame.jpg``, fetched again as soon as it has loaded, at
most 15 times a second), a status row per robot (``/status``, JSON, four times a second),
and with controls: click a cell to send the selected robot there, shift-click (or the cone
mode) to put a cone in the simulated arena or take one out, arrow keys, WASD or the pad to
drive it, one button to stop every robot. ``/layout`` tells the page the grid's geometry;
``POST /api/goal|cone|teleop|stop|go`` are the controls, each checked on the server
(:mod:`services.viewer.controls`). ``/stream`` is the picture as MJPEG for other clients.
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

    def layout_json(self) -> dict[str, Any]: ...


class ControlDoor(Protocol):
    def handle(self, action: str, body: Any) -> dict[str, Any]: ...

    def may_command(self) -> bool: ...


MAX_BODY = 4096  # bytes of a control request: a click is ~40


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>nxt-gridnav</title>
<style>
body{background:#1e1e1e;color:#ddd;font-family:sans-serif;margin:12px}
#wrap{display:flex;gap:16px;align-items:flex-start}
#map{max-width:70vw;image-rendering:pixelated;cursor:crosshair;user-select:none}
table{border-collapse:collapse;font-size:14px}td,th{padding:2px 8px;border-bottom:1px solid #444}
tr.sel{background:#35506b}button{margin:2px;padding:6px 10px}
#stop{background:#b22;color:#fff;font-weight:bold}#reply{min-height:1.4em;color:#fc6}
.pad button{width:48px}
</style></head>
<body><h3>nxt-gridnav</h3><div id="status">waiting for the mission...</div>
<div id="wrap"><img id="map" src="/frame.jpg" alt="map" draggable="false">
<div id="side"><table id="robots"><thead><tr><th>robot</th><th>state</th><th>cell</th>
<th>heading</th><th>moves</th><th>goal</th><th>link</th></tr></thead><tbody></tbody></table>
<div id="controls" hidden>
<p>click a cell: send the selected robot there; shift-click (or cone mode): a cone in or out</p>
<label><input type="checkbox" id="conemode"> cone mode</label>
<div class="pad"><button id="up">&uarr;</button><br><button id="left">&larr;</button>
<button id="halt">&#9632;</button><button id="right">&rarr;</button><br>
<button id="down">&darr;</button></div>
<p>arrow keys or WASD drive the selected robot; space stops it</p>
<button id="stop">STOP ALL</button> <button id="go" hidden>go on</button>
</div><div id="reply"></div></div></div>
<script>
let layout = null, selected = '', frames = 0;
const $ = id => document.getElementById(id);
function say(r) {
  $('reply').textContent = r.accepted ? 'accepted' :
    ('refused: ' + r.reason + (r.detail ? ' (' + r.detail + ')' : ''));
}
function post(action, body) {
  return fetch('/api/' + action, {method: 'POST', headers: {'Content-Type': 'application/json'},
    body: JSON.stringify(body || {})}).then(r => r.json()).then(r => { say(r); return r; });
}
function frame() {
  const t0 = performance.now(), img = new Image();
  img.onload = () => { $('map').src = img.src; frames++;
    setTimeout(frame, Math.max(0, 66 - (performance.now() - t0))); };
  img.onerror = () => setTimeout(frame, 500);
  img.src = '/frame.jpg?n=' + frames;
}
function cell(ev) {
  const img = $('map'), k = img.naturalWidth / img.clientWidth;
  const u = ev.offsetX * k, v = ev.offsetY * k;
  if (v >= layout.rows * layout.px || u >= layout.cols * layout.px) return null;
  return {x: Math.floor(u / layout.px), y: layout.rows - 1 - Math.floor(v / layout.px)};
}
function row(name, s) {
  return '<tr data-robot="' + name + '"' + (name === selected ? ' class="sel"' : '') + '><td>' +
    (name || 'robot') + '</td><td>' + (s.outcome || s.state) + '</td><td>' + s.cell +
    '</td><td>' + (s.heading || '') + '</td><td>' + s.moves + '</td><td>' + (s.goal || '') +
    '</td><td>' + (s.link || '') + '</td></tr>';
}
function status() {
  fetch('/status').then(r => r.json()).then(s => {
    const rs = s.robots || {'': s};
    $('robots').tBodies[0].innerHTML = Object.entries(rs).map(([n, v]) => row(n, v)).join('');
    if (!s.robots) $('status').textContent = 't ' + s.t_s.toFixed(1) + ' s, cell (' + s.cell +
      '), moves ' + s.moves + ', scans ' + s.scans + ', replans ' + s.replans +
      (s.outcome ? ', ' + s.outcome : ', ' + s.state);
    else $('status').textContent = Object.keys(rs).length + ' robots' + (s.held ? ', held' : '');
  }).catch(() => {});
}
const KEYS = {ArrowUp: [1, 0], w: [1, 0], ArrowDown: [-1, 0], s: [-1, 0], ArrowLeft: [0, 1],
              a: [0, 1], ArrowRight: [0, -1], d: [0, -1], ' ': [0, 0]};
function drive(f, t) { return post('teleop', {robot: selected, v: f * layout.linear,
                                              w: t * layout.angular}); }
// Read-only until the server may command (--control, an identity the navigation role
// answers): asked again every 2 s.
function setup() { fetch('/layout').then(r => r.json()).then(l => {
  layout = l; if (selected === '') selected = l.robots[0];
  if (!l.control) { setTimeout(setup, 2000); return; }
  $('controls').hidden = false; $('go').hidden = l.robots[0] === '';
  $('map').addEventListener('click', ev => {
    const c = cell(ev); if (!c) return;
    if (ev.shiftKey || $('conemode').checked) post('cone', c);
    else post('goal', {robot: selected, x: c.x, y: c.y});
  });
  $('robots').addEventListener('click', ev => {
    const tr = ev.target.closest('tr'); if (tr && tr.dataset.robot !== undefined)
      selected = tr.dataset.robot; });
  // A held key drives: its twist again every 100 ms until it is let go (a browser's own key
  // repeat is slower to start than the robot's 0.5 s cmd_vel timeout).
  const held = {};
  document.addEventListener('keydown', ev => {
    const k = KEYS[ev.key] || KEYS[ev.key.toLowerCase()];
    if (!k) return;
    ev.preventDefault();
    if (held[ev.key]) return;
    drive(k[0], k[1]);
    if (k[0] || k[1]) held[ev.key] = setInterval(() => drive(k[0], k[1]), 100);
  });
  document.addEventListener('keyup', ev => { clearInterval(held[ev.key]); delete held[ev.key]; });
  for (const [id, f, t] of [['up', 1, 0], ['down', -1, 0], ['left', 0, 1], ['right', 0, -1],
                            ['halt', 0, 0]]) {
    let timer = null;
    $(id).addEventListener('mousedown', () => { drive(f, t);
      timer = setInterval(() => drive(f, t), 100); });
    for (const e of ['mouseup', 'mouseleave'])
      $(id).addEventListener(e, () => { clearInterval(timer); timer = null; });
  }
  $('stop').addEventListener('click', () => post('stop'));
  $('go').addEventListener('click', () => post('go'));
}).catch(() => setTimeout(setup, 2000)); }
setup(); frame(); status(); setInterval(status, 250);
</script></body></html>
"""


def serve_live_page(viewer: FrameSource, host: str, port: int,
                    controls: ControlDoor | None = None) -> ThreadingHTTPServer:
    """Serve the page for ``viewer`` on ``host:port`` from a thread of its own; shut it down when
    done. With ``controls`` the page's buttons work (``POST /api/ACTION``); without, it is
    read-only: the controls are hidden and every POST is refused (403)."""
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
            elif path == "/layout":
                may = controls is not None and controls.may_command()
                self._send(json.dumps({**viewer.layout_json(), "control": may}).encode(),
                           "application/json")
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

        def do_POST(self) -> None:  # noqa: N802 - the http.server API
            path = self.path.split("?", 1)[0]
            if not path.startswith("/api/"):
                self.send_error(404)
                return
            if controls is None or not controls.may_command():
                self._json(403, {"accepted": False, "reason": "read_only",
                                 "detail": "this page is read-only: start the viewer with "
                                           "--control and credentials allowed to command "
                                           "(and a navigation role up)"})
                return
            try:
                length = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                length = -1
            if not 0 <= length <= MAX_BODY:
                self._json(413, {"accepted": False, "reason": "bad_request",
                                 "detail": f"a body of 0..{MAX_BODY} bytes"})
                return
            try:
                body = json.loads(self.rfile.read(length) or b"{}")
            except ValueError:
                self._json(400, {"accepted": False, "reason": "bad_request",
                                 "detail": "the body is not JSON"})
                return
            self._json(200, controls.handle(path[len("/api/"):], body))

        def _json(self, code: int, obj: dict[str, Any]) -> None:
            body = json.dumps(obj).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

    server = ThreadingHTTPServer((host, port), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="http", daemon=True).start()
    return server
