// streamrec's live view: one WebSocket (/ws). The server sends a snapshot (hello, health,
// every session's last pose, symbols and recent events), then what is new. The page sends
// which session it shows, and, where the run teaches (run --teach), the teacher's commands.
"use strict";

const view = {
  points: [], bones: [], up: "z", history: 30, health: null,
  sessions: new Map(), current: null, wanted: null, dirty: true,
  ended: false, frames: -1, framesAt: 0, // the last frame count and when it last grew
};

// After this long without a new frame the stream reads as stale, not live.
const STALE_MS = 2000;

function session(name) {
  let s = view.sessions.get(name);
  if (!s) {
    s = { pose: null, t: 0, symbols: new Map(), events: [], newest: -Infinity,
          last: null, missing: [], // the newest motion; per point, its share unseen
          truth: [], period: 0 };  // a replayed file's labels, and its loop's pass
    view.sessions.set(name, s);
    if (view.current === null || name === view.wanted) choose(name);
    renderTabs();
  }
  return s;
}

function take(msg) {
  switch (msg.type) {
    case "hello":
      view.points = msg.points; view.bones = msg.bones; view.up = msg.up;
      view.history = msg.history_s; view.sessions.clear(); view.current = null;
      document.getElementById("window").textContent = String(view.history);
      renderTabs();
      break;
    case "health":
      view.health = msg;
      if (msg.frames !== view.frames) { view.frames = msg.frames; view.framesAt = Date.now(); }
      if (msg.ended) view.ended = true;
      break;
    case "end": view.ended = true; break;
    case "teach": { // run --teach: the panel, and the teacher's last answer
      document.getElementById("teach").hidden = false;
      document.getElementById("teach-text").textContent = `${msg.text} (${msg.examples} examples)`;
      break;
    }
    case "pose": {
      const s = session(msg.session);
      s.pose = msg.p; s.t = msg.t; s.newest = Math.max(s.newest, msg.t);
      msg.p.forEach((p, i) => { // (a moving share over about the last 30 poses)
        const gone = !p || p[0] === null ? 1 : 0;
        s.missing[i] = s.missing[i] === undefined ? gone : 0.967 * s.missing[i] + 0.033 * gone;
      });
      break;
    }
    case "segment": session(msg.session).symbols.set(msg.part, msg); break;
    case "truth": {
      const s = session(msg.session);
      s.truth = msg.labels; s.period = msg.period;
      break;
    }
    case "motion": case "candidate": case "cancel": {
      const s = session(msg.session);
      s.events.push(msg);
      if (msg.type === "motion" && (!s.last || msg.end >= s.last.end)) s.last = msg;
      s.newest = Math.max(s.newest, msg.end ?? msg.start);
      const old = s.newest - view.history;
      while (s.events.length && (s.events[0].end ?? s.events[0].start) < old) s.events.shift();
      break;
    }
  }
  view.dirty = true;
}

let socket = null;
function choose(name) { // the session shown: its poses come to this page only
  view.current = name; view.wanted = name; view.dirty = true;
  if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify({ watch: name }));
}

let delay = 250;
function connect() {
  const link = document.getElementById("link");
  const ws = new WebSocket(`ws://${location.host}/ws`);
  socket = ws;
  ws.onopen = () => {
    view.connected = true; delay = 250; showLink();
    if (view.current !== null) choose(view.current);
  };
  ws.onmessage = (e) => JSON.parse(e.data).forEach(take); // a frame: an array of messages
  ws.onclose = () => {
    view.connected = false;
    link.textContent = view.ended ? "stream ended" : "reconnecting";
    link.className = view.ended ? "ended" : "down";
    setTimeout(connect, delay); delay = Math.min(delay * 2, 5000);
  };
}

function teach(verb) { // a command for the session shown (record: with the label typed)
  if (!socket || socket.readyState !== WebSocket.OPEN) return;
  const msg = { teach: verb, session: view.current || "" };
  if (verb === "record") msg.label = document.getElementById("teach-label").value.trim();
  socket.send(JSON.stringify(msg));
}
for (const verb of ["record", "stop", "cancel", "train"]) {
  document.getElementById(`teach-${verb}`).onclick = () => teach(verb);
}

function renderTabs() {
  const nav = document.getElementById("sessions");
  nav.replaceChildren(...[...view.sessions.keys()].sort().map((name) => {
    const b = document.createElement("button");
    b.textContent = name;
    b.className = name === view.current ? "current" : "";
    b.onclick = () => { choose(name); renderTabs(); };
    return b;
  }));
}

function axes() {
  const sign = view.up.startsWith("-") ? -1 : 1;
  const u = "xyz".indexOf(view.up.replace("-", ""));
  const rest = [0, 1, 2].filter((i) => i !== u);
  return { u, sign, front: rest[0], side: rest[1] };
}

function drawSkeleton(canvas, pose, horizontal) {
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  if (!pose) return;
  const { u, sign } = axes();
  const ok = pose.filter((p) => p && p[0] !== null);
  if (!ok.length) return;
  const cx = ok.reduce((a, p) => a + p[horizontal], 0) / ok.length;
  const low = Math.min(...ok.map((p) => sign * p[u]));
  const scale = (canvas.height - 30) / 2.2; // 2.2 m of height
  const xy = (p) => [canvas.width / 2 + (p[horizontal] - cx) * scale,
                     canvas.height - 15 - (sign * p[u] - low) * scale];
  const index = new Map(view.points.map((name, i) => [name, i]));
  g.strokeStyle = "#20303f"; g.lineWidth = 3;
  for (const [a, b] of view.bones) {
    const pa = pose[index.get(a)], pb = pose[index.get(b)];
    if (!pa || !pb || pa[0] === null || pb[0] === null) continue;
    g.beginPath(); g.moveTo(...xy(pa)); g.lineTo(...xy(pb)); g.stroke();
  }
  g.fillStyle = "#d0602a";
  for (const p of ok) { const [x, y] = xy(p); g.fillRect(x - 2, y - 2, 4, 4); }
}

function drawTimeline(s) {
  const c = document.getElementById("timeline"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const right = s.newest, left = right - view.history;
  const x = (t) => ((t - left) / view.history) * (c.width - 20) + 10;
  g.strokeStyle = "#bbb"; g.fillStyle = "#888"; g.font = "10px sans-serif";
  for (let t = Math.ceil(left / 5) * 5; t <= right; t += 5) {
    g.beginPath(); g.moveTo(x(t), 0); g.lineTo(x(t), c.height - 12); g.stroke();
    g.fillText(`${t.toFixed(0)} s`, x(t) + 2, c.height - 2);
  }
  const free = { motion: -Infinity, candidate: -Infinity, cancel: -Infinity, truth: -Infinity };
  const label = (kind, text, at, y, font, room = Infinity) => { // never over another label
    g.font = font;
    const w = g.measureText(text).width;
    if (at < free[kind] || w > room) return;
    g.fillText(text, at, y); free[kind] = at + w + 6;
  };
  if (s.truth.length) { // the true motions, under the recognized ones (every pass of a loop)
    const first = s.period > 0 ? Math.floor(left / s.period) : 0;
    const last = s.period > 0 ? Math.floor(right / s.period) : 0;
    for (let k = first; k <= last; k++) {
      for (const [name, a, b] of s.truth) {
        const t0 = a + k * s.period, t1 = b + k * s.period;
        if (t1 < left || t0 > right) continue;
        const w = Math.max(2, x(t1) - x(t0));
        g.fillStyle = "#d8dde3"; g.fillRect(x(t0), 90, w, 16);
        g.fillStyle = "#445"; label("truth", name, x(t0) + 2, 102, "10px sans-serif", w - 3);
      }
    }
  }
  for (const e of s.events) {
    if (e.type === "motion") {
      const w = Math.max(2, x(e.end) - x(e.start));
      g.fillStyle = "#1d5f9e"; g.fillRect(x(e.start), 8, w, 30);
      g.fillStyle = "#fff"; label("motion", e.label, x(e.start) + 3, 27, "11px sans-serif", w - 4);
    } else if (e.type === "candidate") {
      g.strokeStyle = "#8a6d00"; g.strokeRect(x(e.start), 46, Math.max(2, x(e.decided_at) - x(e.start)), 18);
      g.fillStyle = "#8a6d00"; label("candidate", e.label + "?", x(e.start) + 2, 59, "10px sans-serif");
    } else if (e.type === "cancel") {
      g.fillStyle = "#a33"; label("cancel", "x " + e.label, x(e.start), 82, "12px sans-serif");
    }
  }
}

function renderLast(s) { // the newest motion, large: readable across the room
  const m = s && s.last;
  document.getElementById("last-label").textContent = m ? m.label : "no motion yet";
  document.getElementById("last-detail").textContent =
    m ? `${m.start.toFixed(2)}-${m.end.toFixed(2)} s, score ${m.score.toFixed(2)}` : "";
}

function renderDropouts(s) {
  const rows = s ? view.points.map((name, i) => [name, s.missing[i] || 0])
    .filter(([, share]) => share >= 0.005).sort((a, b) => b[1] - a[1]) : [];
  const body = document.querySelector("#dropouts tbody");
  if (!rows.length) {
    const tr = document.createElement("tr"), td = document.createElement("td");
    td.textContent = s && s.pose ? "every point seen" : "-"; tr.append(td);
    body.replaceChildren(tr);
    return;
  }
  body.replaceChildren(...rows.map(([name, share]) => {
    const tr = document.createElement("tr");
    for (const v of [name, `${Math.round(100 * share)} %`]) {
      const td = document.createElement("td"); td.textContent = v;
      if (share >= 0.2) td.className = "bad";
      tr.append(td);
    }
    return tr;
  }));
}

function showLink() { // live, stale (no frames for a while) or ended
  const link = document.getElementById("link");
  if (!view.connected) return;
  let text = "live", cls = "up";
  const idle = Date.now() - view.framesAt;
  if (view.ended) { text = "stream ended"; cls = "ended"; }
  else if (view.frames >= 0 && idle > STALE_MS) {
    text = `stale: no frames for ${(idle / 1000).toFixed(0)} s`; cls = "stale";
  }
  if (link.textContent !== text) link.textContent = text;
  if (link.className !== cls) link.className = cls;
}

function renderHealth() {
  const h = view.health, el = document.getElementById("health");
  if (!h) return;
  const lost = Object.entries(h.losses || {}).filter(([, n]) => n > 0)
    .map(([k, n]) => `${k} ${n}`).join(", ") || "none";
  const ms = (v) => (v === null ? "-" : `${v.toFixed(2)} ms`);
  el.textContent = `${h.fps.toFixed(0)} frames/s  frames ${h.frames}  sessions ${h.sessions}  ` +
    `motions ${h.motions}  lost: ${lost}  latency p50 ${ms(h.latency_p50_ms)} p99 ` +
    `${ms(h.latency_p99_ms)}  view dropped ${h.view_dropped}`;
}

function render() {
  showLink();
  if (view.dirty) {
    view.dirty = false;
    renderHealth();
    const s = view.current === null ? null : view.sessions.get(view.current);
    const { front, side } = axes();
    drawSkeleton(document.getElementById("front"), s && s.pose, front);
    drawSkeleton(document.getElementById("side"), s && s.pose, side);
    const rows = s ? [...s.symbols.values()].sort((a, b) => a.part.localeCompare(b.part)) : [];
    document.querySelector("#parts tbody").replaceChildren(...rows.map((m) => {
      const tr = document.createElement("tr");
      for (const v of [m.part, m.symbol, `${m.start.toFixed(2)}-${m.end.toFixed(2)} s`]) {
        const td = document.createElement("td"); td.textContent = String(v); tr.append(td);
      }
      return tr;
    }));
    renderLast(s);
    renderDropouts(s);
    const c = document.getElementById("timeline"); // as wide as it is shown
    if (c.clientWidth && c.width !== c.clientWidth) c.width = c.clientWidth;
    if (s) drawTimeline(s);
    const list = s ? s.events.slice(-40).reverse() : [];
    document.getElementById("events").replaceChildren(...list.map((e) => {
      const li = document.createElement("li");
      li.className = e.type;
      li.textContent = e.type === "motion"
        ? `${e.label} ${e.start.toFixed(2)}-${e.end.toFixed(2)} s score ${e.score.toFixed(3)}`
        : `${e.type} ${e.label} from ${e.start.toFixed(2)} s`;
      return li;
    }));
  }
  setTimeout(() => requestAnimationFrame(render), 33); // at most 30 frames/s
}

connect();
render();
window.addEventListener("resize", () => { view.dirty = true; });
