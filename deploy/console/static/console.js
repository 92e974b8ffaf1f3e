// The operator console: draws what the loop sees and sends what the operator decides.
// Frames arrive as a JSON "frame" message followed by its JPEG; each one drawn is
// answered with an ack, so the server only ever sends the newest frame a viewer can take.
"use strict";

const $ = (id) => document.getElementById(id);
const canvas = $("image");
const ctx = canvas.getContext("2d");
const stats = { frames: 0, lastDelayMs: null, delaysMs: [], connected: false, lastView: null, answers: [] };
window.kbarena = stats;

let ws = null;
let pending = null;        // the frame message whose image is on its way
let clockOffset = 0;       // server wall clock minus ours, seconds
let bestRtt = Infinity;
let frameTimes = [];
let lastPanel = -Infinity;
const PANEL_MS = 250;     // how often the state panel is redrawn, ms
let retry = 500;

const operator = $("operator");
operator.value = localStorage.getItem("kbarena.operator") || "";
operator.addEventListener("change", () => localStorage.setItem("kbarena.operator", operator.value));

function nowServer() { return Date.now() / 1000 + clockOffset; }

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(obj)); return true; }
  showAnswer("not connected: the action was not sent", false);
  return false;
}

function control(action, extra) {
  return send(Object.assign({ type: "control", action: action, operator: operator.value || "operator" }, extra || {}));
}

function showAnswer(text, ok) {
  const a = $("answer");
  a.textContent = text;
  a.style.color = ok ? "" : "#e04848";
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(proto + "//" + location.host + "/ws");
  ws.binaryType = "blob";
  ws.onopen = () => { stats.connected = true; retry = 500; setConn("live", "ok"); ping(); };
  ws.onclose = () => {
    stats.connected = false; setConn("disconnected, retrying", "bad");
    setTimeout(connect, retry); retry = Math.min(retry * 2, 5000);
  };
  ws.onerror = () => {};
  ws.onmessage = (ev) => {
    if (typeof ev.data !== "string") { onImage(ev.data); return; }
    let m;
    try { m = JSON.parse(ev.data); } catch (e) { return; }
    if (m.type === "hello") onHello(m);
    else if (m.type === "frame") { if (m.has_image) pending = m; else { draw(null, m); ack(); } }
    else if (m.type === "pong") onPong(m);
    else if (m.type === "answer") { stats.answers.push(m); showAnswer(m.text, m.ok); }
  };
}

function setConn(text, cls) { const c = $("conn"); c.textContent = text; c.className = "badge " + cls; }

function onHello(m) {
  clockOffset = m.server_wall - Date.now() / 1000;
  $("arena-name").textContent = m.arena || "";
  showEvents(m.events || []);
}

function ping() {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  ws.send(JSON.stringify({ type: "ping", id: Date.now() / 1000 }));
}
setInterval(ping, 2000);

function onPong(m) {
  const t1 = Date.now() / 1000;
  const rtt = t1 - m.id;
  if (rtt <= bestRtt * 1.5) {      // the quickest round trips say most about the clocks
    bestRtt = Math.min(bestRtt, rtt);
    clockOffset = m.server_wall - (m.id + rtt / 2);
  }
}

// Each ack says how wide the page shows the image (device pixels): the server
// sends no more pixels than that, so a phone or a small window costs less to feed.
function ack() {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  const w = Math.round(canvas.clientWidth * (window.devicePixelRatio || 1));
  ws.send(w > 0 ? JSON.stringify({ type: "ack", width: w }) : '{"type":"ack"}');
}

async function onImage(blob) {
  const view = pending; pending = null;
  if (!view) { ack(); return; }
  try {
    const bmp = await createImageBitmap(blob);
    draw(bmp, view);
    bmp.close();
  } catch (e) {
    showAnswer("a frame could not be decoded", false);
  }
  ack();
}

function poly(points, colour, width, closed, dash) {
  if (!points || points.length < 2) return;
  ctx.beginPath();
  ctx.setLineDash(dash || []);
  ctx.moveTo(points[0][0], points[0][1]);
  for (let i = 1; i < points.length; i++) ctx.lineTo(points[i][0], points[i][1]);
  if (closed) ctx.closePath();
  ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.stroke();
  ctx.setLineDash([]);
}

function draw(bmp, v) {
  if (canvas.width !== v.image.width || canvas.height !== v.image.height) {
    canvas.width = v.image.width; canvas.height = v.image.height;
  }
  if (bmp) ctx.drawImage(bmp, 0, 0, canvas.width, canvas.height);
  else { ctx.fillStyle = "#000"; ctx.fillRect(0, 0, canvas.width, canvas.height); }
  for (const g of v.goals) poly(g.outline, g.current ? "#dc3cc8" : "rgba(220,60,200,0.45)", 2, true, g.current ? [] : [6, 4]);
  poly(v.path, "#ff9f40", 2, false, [8, 5]);
  for (const p of v.parts) poly(p.outline, "#3cc83c", 2, true);
  // All robots in one path, stroked once: a stroke per robot cost the page more than the image.
  ctx.strokeStyle = "#00c8dc"; ctx.lineWidth = 1.5;
  const r = Math.max(2, v.robot_radius_px);
  ctx.beginPath();
  for (const [x, y] of v.robots) { ctx.moveTo(x + r, y); ctx.arc(x, y, r, 0, 2 * Math.PI); }
  ctx.stroke();
  if (v.light) {
    ctx.beginPath(); ctx.arc(v.light.center[0], v.light.center[1], v.light.radius_px, 0, 2 * Math.PI);
    ctx.strokeStyle = "#ffd700"; ctx.lineWidth = 1.5; ctx.stroke();
  }
  if (v.target) {
    const [x, y] = v.target.px; ctx.strokeStyle = "#ffd700"; ctx.lineWidth = 2.5;
    ctx.beginPath(); ctx.moveTo(x - 9, y); ctx.lineTo(x + 9, y); ctx.moveTo(x, y - 9); ctx.lineTo(x, y + 9); ctx.stroke();
  }
  const delayMs = (nowServer() - v.capture_wall) * 1000;
  stats.frames += 1; stats.lastDelayMs = delayMs; stats.lastView = v;
  stats.delaysMs.push(delayMs); if (stats.delaysMs.length > 1000) stats.delaysMs.shift();
  const t = performance.now(); frameTimes.push(t); while (frameTimes.length && t - frameTimes[0] > 2000) frameTimes.shift();
  // Text is re-laid out and repainted whenever it changes: the figures and the
  // panel are rewritten a few times a second, not with every frame (an e-stop at once).
  if (t - lastPanel >= PANEL_MS || v.light_status && v.light_status.state === "estop") {
    lastPanel = t;
    $("delay").textContent = delayMs.toFixed(0);
    // The image is shown as soon as it is read; until the tracker is done with it the overlay is the frame before's.
    $("overlay-age").textContent = "+" + (v.state_capture_wall == null ? 0
      : (v.capture_wall - v.state_capture_wall) * 1000).toFixed(0);
    $("fps").textContent = (frameTimes.length / 2).toFixed(1);
    panel(v);
  }
}

function badgeFor(state) { return { armed: "ok", safe: "warn", estop: "bad", fault: "bad" }[state] || "off"; }

function panel(v) {
  $("arena-time").textContent = v.t.toFixed(1);
  $("robots-seen").textContent = v.robots_seen + " of " + v.robots_expected;
  $("state-fresh").textContent = v.stale ? "STALE (camera or tracker)" : "fresh";
  $("state-fresh").style.color = v.stale ? "#e04848" : "";
  $("controller").textContent = v.controller || "–";
  $("phase").textContent = v.phase || "–";
  $("mode").textContent = v.mode || "–";
  $("recording").textContent = v.recording && v.recording.on ? ("on: " + v.recording.file) : "off";
  $("viewers").textContent = v.viewers;
  const ls = v.light_status;
  const st = $("light-state");
  st.textContent = ls ? ls.state : "no light";
  st.className = "badge " + (ls ? badgeFor(ls.state) : "off");
  $("light-clamped").classList.toggle("hidden", !(ls && ls.clamped));
  $("light-detail").textContent = ls ? (ls.backend + ", link " + ls.link + (ls.detail ? "; " + ls.detail : "")) : "";
  $("estop").classList.toggle("engaged", !!(ls && ls.state === "estop"));
  const body = $("parts").querySelector("tbody");
  body.replaceChildren(...v.parts.map((p) => row([p.id + " " + p.shape, p.x.toFixed(3) + ", " + p.y.toFixed(3),
    p.theta_deg.toFixed(1), p.error_mm == null ? "–" : p.error_mm.toFixed(0) + " mm " + (p.error_deg >= 0 ? "+" : "") + p.error_deg.toFixed(1) + "°"])));
  const nodes = $("nodes").querySelector("tbody");
  nodes.replaceChildren(...Object.entries(v.heartbeats || {}).map(([n, age]) =>
    row([n, age == null ? "never" : age.toFixed(1) + " s ago"], age == null || age > 2 ? "#e04848" : "")));
  const sel = $("choice");
  const want = (v.choices || []).join("|");
  if (sel.dataset.choices !== want) {
    sel.dataset.choices = want;
    sel.replaceChildren(...(v.choices || []).map((c) => { const o = document.createElement("option"); o.textContent = c; return o; }));
  }
  if (v.events) showEvents(v.events);
}

function row(cells, colour) {
  const tr = document.createElement("tr");
  for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); }
  if (colour) tr.style.color = colour;
  return tr;
}

function showEvents(events) {
  $("events").replaceChildren(...events.slice(-8).reverse().map((e) => {
    const li = document.createElement("li");
    li.textContent = new Date(e.wall * 1000).toLocaleTimeString() + " " + e.who + ": " + e.text;
    return li;
  }));
}

$("estop").addEventListener("click", () => { stats.estopClickWall = Date.now() / 1000; control("estop"); });
$("start").addEventListener("click", () => control("start"));
$("pause").addEventListener("click", () => control("pause"));
$("stop").addEventListener("click", () => control("stop"));
$("select").addEventListener("click", () => { const c = $("choice").value; if (c) control("select", { choice: c }); });
const dialog = $("reset-dialog");
$("reset").addEventListener("click", () => dialog.showModal());
dialog.addEventListener("close", () => { if (dialog.returnValue === "confirm") control("reset", { confirm: "reset" }); });
$("jog").addEventListener("change", (e) => canvas.classList.toggle("jog", e.target.checked));
canvas.addEventListener("click", (e) => {
  if (!$("jog").checked || !stats.lastView) return;
  const rect = canvas.getBoundingClientRect();
  const u = (e.clientX - rect.left) * canvas.width / rect.width;
  const v = (e.clientY - rect.top) * canvas.height / rect.height;
  control("jog", { u: u, v: v, scale: stats.lastView.scale });
});
document.addEventListener("keydown", (e) => { if (e.key === "Escape" && !dialog.open) control("estop"); });

connect();
