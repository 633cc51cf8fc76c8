// The edge's live dashboard: draws the state document of /api/state,
// then each one /api/events pushes (server-sent events). No libraries,
// nothing fetched from elsewhere.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const $ = (id) => document.getElementById(id);

function el(name, attrs, parent) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

function fmt(v, digits = 1, unit = "") {
  return v === null || v === undefined ? "–" : `${Number(v).toFixed(digits)}${unit}`;
}

// Pale blue (an idle link) to dark blue (the busiest one); red is kept
// for lost UAVs.
function loadColour(load) {
  const l = Math.max(0, Math.min(1, load));
  return `hsl(212, 75%, ${78 - 50 * l}%)`;
}

function hopName(h) {
  return h === null || h === undefined ? "–" : h === "edge" ? "σ" : `UAV ${h}`;
}

function drawMap(s) {
  const map = $("map");
  map.replaceChildren();
  if (!s.sigma) {
    el("text", { x: 50, y: 50, "text-anchor": "middle" }, map).textContent = "no plan yet";
    return;
  }
  const pts = [s.sigma];
  for (const t of s.targets) pts.push([t.x, t.y]);
  for (const u of s.uavs) { pts.push([u.x, u.y]); if (u.live) pts.push(u.live); }
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const pad = Math.max(5, (s.r_com || 10) * 0.3);
  const x0 = Math.min(...xs) - pad, x1 = Math.max(...xs) + pad;
  const y0 = Math.min(...ys) - pad, y1 = Math.max(...ys) + pad;
  const span = Math.max(x1 - x0, y1 - y0, 1);
  // Mission metres (y north) to the 100 × 100 view box (y down).
  const X = (x) => ((x - x0) / span) * 100;
  const Y = (y) => 100 - ((y - y0) / span) * 100;
  const r = 100 / 60;
  const at = {};
  for (const u of s.uavs) at[u.id] = u.live || [u.x, u.y];
  const links = el("g", { id: "links" }, map);
  for (const l of s.links) {
    const a = at[l.from];
    const b = l.to === "edge" ? s.sigma : at[l.to];
    if (!a || !b) continue;
    const line = el("line", {
      class: "link", "data-from": l.from, "data-to": l.to,
      x1: X(a[0]), y1: Y(a[1]), x2: X(b[0]), y2: Y(b[1]),
      stroke: loadColour(l.load),
      "stroke-width": 0.4 + 1.2 * Math.max(0, Math.min(1, l.load)),
    }, links);
    el("title", {}, line).textContent = `UAV ${l.from} → ${hopName(l.to)}: ${fmt(l.tasks_per_s)} tasks/s`;
  }
  el("rect", { class: "sigma", id: "sigma", x: X(s.sigma[0]) - r, y: Y(s.sigma[1]) - r, width: 2 * r, height: 2 * r }, map);
  el("text", { x: X(s.sigma[0]), y: Y(s.sigma[1]) + 2.4 * r, "text-anchor": "middle" }, map).textContent = "σ";
  for (const t of s.targets) {
    const g = el("g", { class: "target-marker", "data-target": t.id }, map);
    const cx = X(t.x), cy = Y(t.y);
    el("polygon", {
      class: t.covered ? "target" : "target uncovered",
      points: `${cx},${cy - 1.3 * r} ${cx + 1.3 * r},${cy} ${cx},${cy + 1.3 * r} ${cx - 1.3 * r},${cy}`,
    }, g);
    el("text", { x: cx + 1.6 * r, y: cy - 0.6 * r }, g).textContent =
      `T${t.id} ${t.scenario} ${fmt(t.accomplished_pct, 0, "%")}`;
  }
  for (const u of s.uavs) {
    const lost = u.alive === false;
    const p = at[u.id];
    if (u.live) {
      // Where it was planned to be, when it is elsewhere.
      el("circle", { class: "ghost", cx: X(u.x), cy: Y(u.y), r: r * 0.7 }, map);
    }
    const g = el("g", { class: "uav-marker", "data-uav": u.id }, map);
    el("circle", { class: `uav ${lost ? "lost" : u.role}`, cx: X(p[0]), cy: Y(p[1]), r: r * 0.9 }, g);
    el("text", { x: X(p[0]) + r, y: Y(p[1]) + 1.8 * r }, g).textContent =
      `${u.id}${u.level ? " L" + u.level : ""}`;
    el("title", {}, g).textContent = `UAV ${u.id}: ${lost ? "lost" : u.role}`;
  }
}

function drawTables(s) {
  $("window").textContent = s.window_s;
  $("planner").textContent = s.planner ? `planner ${s.planner} · expects ${fmt(s.expected_accomplished_per_s)} accomplished/s` : "no plan";
  $("totals").textContent = `${fmt(s.delivered_per_s)} tasks/s delivered · ${fmt(s.accomplished_per_s)} accomplished/s`;
  const tb = $("targets").tBodies[0];
  tb.replaceChildren();
  for (const t of s.targets) {
    const tr = tb.insertRow();
    tr.dataset.target = t.id;
    for (const v of [t.id, t.scenario, t.covered ? fmt(t.accomplished_pct, 1, " %") : "not covered", fmt(t.expected_pct, 1, " %"), fmt(t.accomplished_per_s)]) {
      tr.insertCell().textContent = v;
    }
  }
  const L = s.latency;
  $("lat-count").textContent = L.count;
  $("lat-p50").textContent = L.p50_ms === null ? "–" : `≤ ${L.p50_ms} ms`;
  $("lat-p90").textContent = L.p90_ms === null ? "–" : `≤ ${L.p90_ms} ms`;
  $("lat-p99").textContent = L.p99_ms === null ? "–" : `≤ ${L.p99_ms} ms`;
  $("lat-deadline").textContent = `${L.deadline_ms} ms`;
  const ub = $("uavs").tBodies[0];
  ub.replaceChildren();
  for (const u of s.uavs) {
    const tr = ub.insertRow();
    tr.dataset.uav = u.id;
    const hb = u.alive === null || u.alive === undefined ? "–" : u.alive ? `${fmt(u.silent_s)} s ago` : `lost (${fmt(u.silent_s)} s)`;
    for (const v of [u.id, u.role, u.level ?? "–", hopName(u.next_hop), hb, u.battery_percent === null ? "–" : `${u.battery_percent} %`, fmt(u.delivered_per_s)]) {
      tr.insertCell().textContent = v;
    }
  }
  const ev = $("events");
  ev.replaceChildren();
  for (const e of [...s.events].reverse()) {
    const li = document.createElement("li");
    li.dataset.event = e.name;
    const t = document.createElement("time");
    t.textContent = new Date(e.t * 1000).toLocaleTimeString();
    li.append(t, e.text);
    ev.appendChild(li);
  }
}

let updates = 0;

function draw(s) {
  drawMap(s);
  drawTables(s);
  // Read by the browser test: how many documents this page has drawn.
  document.body.dataset.updates = ++updates;
}

async function start() {
  const c = $("connection");
  try {
    const r = await fetch("/api/state");
    draw(await r.json());
  } catch (e) {
    c.textContent = "edge unreachable";
    c.className = "badge down";
  }
  follow();
}

// The event stream; EventSource retries by itself after a dropped
// connection, but not after a refusal (the edge's stream limit), so a
// closed stream is reopened here after a pause.
function follow() {
  const c = $("connection");
  const src = new EventSource("/api/events");
  src.addEventListener("state", (m) => {
    c.textContent = "live";
    c.className = "badge live";
    draw(JSON.parse(m.data));
  });
  src.onerror = () => {
    c.textContent = "reconnecting…";
    c.className = "badge down";
    if (src.readyState === EventSource.CLOSED) setTimeout(follow, 5000);
  };
}

start();
