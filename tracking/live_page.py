"""The live view's page: one HTML file with its script inline (nothing fetched from elsewhere,
so it works offline), served by :class:`tracking.live.LiveView`.

The page opens one server-sent-events stream (``/events``): the tool pushes every image it
draws, with the status and the plan beside it, as one JSON message, so the page shows images at
the rate they are drawn and never shows an image with another moment's status. The last message
says the tool has finished and carries its outcome (the scored fitness, where the results are);
the page then keeps showing that last state.

The layout fits a 1280 x 800 window without scrolling: the camera image takes what the side
column (plan view, status) leaves, and shrinks to the window's height.

``window.liveView`` exposes counters for tests and curious users: messages received, images
loaded, the first and last image numbers seen, messages while the robot's tag was lost, whether
the final message came.
"""

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__ - live view</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
*{box-sizing:border-box}
html,body{height:100%}
body{font-family:sans-serif;margin:0;padding:8px 12px;background:#1d1f21;color:#e0e0e0;display:flex;flex-direction:column}
header{display:flex;gap:12px;align-items:baseline;flex-wrap:wrap;margin-bottom:6px}
h1{font-size:17px;margin:0}
#outcome{font-size:15px;font-weight:bold;color:#7bd88f}
#outcome.bad{color:#ff6b6b}
#main{flex:1;min-height:0;display:grid;grid-template-columns:minmax(0,1fr) 330px;gap:12px}
#left{min-width:0;min-height:0;display:flex;flex-direction:column}
#camera{display:block;max-width:100%;max-height:calc(100vh - 80px);object-fit:contain;background:#000;align-self:flex-start}
#side{min-width:0;overflow:hidden}
#plan{background:#fafafa;border:1px solid #444;display:block;width:320px;height:320px}
table{border-collapse:collapse;margin-top:6px;font-size:13px;width:100%;table-layout:fixed}
td{padding:1px 6px 1px 0;vertical-align:top;overflow-wrap:anywhere}
td:first-child{color:#9a9a9a;width:44%}
.bad{color:#ff6b6b}.good{color:#7bd88f}
#legend{margin-top:4px}#legend>span{margin-right:12px;font-size:13px;white-space:nowrap}
</style></head><body>
<header><h1>__TITLE__</h1><span id="conn" class="bad">connecting...</span><span id="outcome"></span></header>
<div id="main">
<div id="left"><img id="camera" alt="camera image"><div id="legend">
<span style="color:#ffc800">&#9632; robot tag</span><span id="legend-floor" style="color:#00a0ff">&#9633; floor tags</span>
<span style="color:#ff00ff">&#9632; trajectory</span><span style="color:#e62828">&#9675; targets (reach radius)</span>
<span><span style="color:#ff0000">x</span>/<span style="color:#00c800">y</span> floor axes</span></div></div>
<div id="side"><canvas id="plan" width="320" height="320"></canvas><table id="status"></table></div>
</div>
<script>
"use strict";
const img = document.getElementById("camera"), plan = document.getElementById("plan");
const table = document.getElementById("status"), conn = document.getElementById("conn");
const outcome = document.getElementById("outcome"), floorLegend = document.getElementById("legend-floor");
window.liveView = {messages: 0, imagesLoaded: 0, firstImage: null, lastImage: null, planPoints: 0,
                   last: null, natural: null, final: false, tagLost: 0};
img.onload = () => {
  window.liveView.imagesLoaded += 1; window.liveView.natural = [img.naturalWidth, img.naturalHeight];
};
function row(name, value, cls) {
  const tr = document.createElement("tr"), a = document.createElement("td"), b = document.createElement("td");
  a.textContent = name; b.textContent = value; if (cls) b.className = cls; tr.append(a, b); return tr;
}
function showStatus(s) {
  table.replaceChildren();
  for (const [name, value] of Object.entries(s)) {
    let text = value, cls = "";
    if (value === true) { text = "yes"; cls = "good"; } else if (value === false) { text = "no"; cls = "bad"; }
    else if (value === null) { text = "-"; } else if (Array.isArray(value)) { text = value.join(", "); }
    table.append(row(name.replaceAll("_", " "), String(text), cls));
  }
}
function drawPlan(p) {
  const ctx = plan.getContext("2d"), W = plan.width, H = plan.height;
  ctx.clearRect(0, 0, W, H);
  const tags = p.tags || [];
  floorLegend.style.display = tags.length ? "" : "none";
  // the tracker's plan is zoomed on the run (floor tags drawn where they fall), the floor's holds every tag
  const pts = [].concat(p.trajectory || [], p.targets || [], p.fit_tags ? tags : [], [[0, 0]]);
  if (p.extent) pts.push(...p.extent);
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const r = p.radius_m || 0.1, pad = r + 0.1, span = Math.max(x1 - x0, y1 - y0) + 2 * pad;
  const s = W / span, cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const X = x => W / 2 + (x - cx) * s, Y = y => H / 2 - (y - cy) * s;
  ctx.lineWidth = 2; ctx.font = "11px sans-serif";
  ctx.strokeStyle = "#ff0000"; ctx.beginPath(); ctx.moveTo(X(0), Y(0)); ctx.lineTo(X(0.3), Y(0)); ctx.stroke();
  ctx.strokeStyle = "#00c800"; ctx.beginPath(); ctx.moveTo(X(0), Y(0)); ctx.lineTo(X(0), Y(0.3)); ctx.stroke();
  ctx.strokeStyle = "#00a0ff"; ctx.lineWidth = 1.5;
  for (const [x, y] of tags) ctx.strokeRect(X(x) - 4, Y(y) - 4, 8, 8);
  ctx.lineWidth = 2;
  (p.targets || []).forEach(([x, y], i) => {
    const reached = i < (p.targets_reached || 0);
    ctx.strokeStyle = reached ? "#3cc83c" : "#e62828"; ctx.setLineDash(p.provisional ? [5, 4] : []);
    ctx.beginPath(); ctx.arc(X(x), Y(y), r * s, 0, 2 * Math.PI); ctx.stroke();
    ctx.fillStyle = ctx.strokeStyle; ctx.fillText("P" + (i + 1), X(x) + r * s * 0.75 + 3, Y(y) - r * s * 0.75 - 3);
  });
  ctx.setLineDash([]);
  const t = p.trajectory || [];
  window.liveView.planPoints = t.length;
  if (t.length) {
    ctx.strokeStyle = "#ff00ff"; ctx.beginPath(); ctx.moveTo(X(t[0][0]), Y(t[0][1]));
    for (const [x, y] of t) ctx.lineTo(X(x), Y(y));
    ctx.stroke();
    const [ex, ey] = t[t.length - 1]; ctx.fillStyle = "#ff00ff"; ctx.beginPath(); ctx.arc(X(ex), Y(ey), 4, 0, 2 * Math.PI); ctx.fill();
  }
  if (p.start) { ctx.fillStyle = "#3cc83c"; ctx.beginPath(); ctx.arc(X(p.start[0]), Y(p.start[1]), 5, 0, 2 * Math.PI); ctx.fill(); }
  ctx.fillStyle = "#555"; ctx.fillText("floor frame, m (plan view)", 6, H - 6);
}
function handle(data) {
  const v = window.liveView;
  v.messages += 1; v.last = data;
  if (data.jpeg && data.image !== v.lastImage) {
    if (v.firstImage === null) v.firstImage = data.image;
    v.lastImage = data.image;
    img.src = "data:image/jpeg;base64," + data.jpeg;
  }
  if (data.status && data.status.tag_found === false) v.tagLost += 1;
  if (data.error) { conn.textContent = data.error; conn.className = "bad"; }
  showStatus(data.status || {});
  drawPlan(data.plan || {});
  if (data.final) {
    v.final = true;
    conn.textContent = "the tool has finished; this is its last state"; conn.className = "good";
    outcome.textContent = data.outcome || ""; outcome.className = data.failed ? "bad" : "";
  }
}
const events = new EventSource("/events");
events.onopen = () => { if (!window.liveView.final) { conn.textContent = "live"; conn.className = "good"; } };
events.onmessage = (e) => { handle(JSON.parse(e.data)); if (window.liveView.final) events.close(); };
events.onerror = () => {
  if (!window.liveView.final) { conn.textContent = "(no answer: the tool has stopped)"; conn.className = "bad"; }
};
</script></body></html>
"""
