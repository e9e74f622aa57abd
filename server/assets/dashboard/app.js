// corridor dashboard: the floor plan with live tracks (server-sent events
// from /api/v1/world/stream), node status and zone occupancy (polled REST).
// Plain JavaScript, no build step: the server embeds this file.
"use strict";

const SVG_NS = "http://www.w3.org/2000/svg";
const TRAIL_POINTS = 20;
const STREAM_RATE_HZ = 5;
const PREDICT_S = 1.0;
const NODES_EVERY_MS = 2000;
const ZONES_EVERY_MS = 2000;
const CHART_EVERY_MS = 15000;
const CHART_BUCKET = "30s";
const CHART_COLOURS = ["#2563eb", "#d97706", "#059669", "#db2777", "#7c3aed", "#0891b2"];

const $ = (id) => document.getElementById(id);

// The operator token: from the address (`/#token=...`, never sent to the
// server as part of a URL), kept for this tab only.
const TOKEN = (() => {
  const m = location.hash.match(/token=([^&]+)/);
  if (m) {
    sessionStorage.setItem("corridor-token", decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname);
  }
  return sessionStorage.getItem("corridor-token") || "";
})();
const AUTH = TOKEN ? { Authorization: `Bearer ${TOKEN}` } : {};
const state = { site: null, nodes: new Map(), world: null, lastEvent: 0 };

function el(tag, attrs = {}, parent = null) {
  const e = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

// Map frame (x right, y up, metres) to SVG user units (y down).
const P = (x, y) => [x, -y];
const pts = (list) => list.map(([x, y]) => P(x, y).map((v) => v.toFixed(3)).join(",")).join(" ");

class ApiError extends Error {
  constructor(path, status, body) {
    super(`${path}: ${body.code || status} ${body.message || ""}`);
    this.status = status;
  }
}

async function getJSON(path) {
  const r = await fetch(path, { cache: "no-store", headers: AUTH });
  const body = await r.json();
  if (!r.ok) throw new ApiError(path, r.status, body);
  return body;
}

// ---------------------------------------------------------------- floor plan
function drawSite(site) {
  const xs = [], ys = [];
  const take = (x, y) => { xs.push(x); ys.push(y); };
  site.walls.forEach((w) => { take(...w.from); take(...w.to); });
  site.zones.forEach((z) => z.polygon.forEach((p) => take(...p)));
  site.nodes.forEach((n) => take(n.pose.x_m, n.pose.y_m));
  if (!xs.length) { take(-10, -10); take(10, 10); }
  const pad = 1.0;
  const minX = Math.min(...xs) - pad, maxX = Math.max(...xs) + pad;
  const minY = Math.min(...ys) - pad, maxY = Math.max(...ys) + pad;
  $("plan").setAttribute("viewBox", `${minX} ${-maxY} ${maxX - minX} ${maxY - minY}`);
  $("plan").setAttribute("preserveAspectRatio", "xMidYMid meet");

  const zones = $("layer-zones");
  zones.replaceChildren();
  for (const z of site.zones) {
    el("polygon", { class: "zone", points: pts(z.polygon), "data-zone": z.id }, zones);
    const cx = z.polygon.reduce((a, p) => a + p[0], 0) / z.polygon.length;
    const top = Math.max(...z.polygon.map((p) => p[1]));
    const [lx, ly] = P(cx, top - 0.6);
    const t = el("text", { class: "zone-label", x: lx, y: ly, "text-anchor": "middle" }, zones);
    t.textContent = z.name;
  }
  const walls = $("layer-walls");
  walls.replaceChildren();
  for (const w of site.walls) {
    const [x1, y1] = P(...w.from), [x2, y2] = P(...w.to);
    el("line", { class: "wall", x1, y1, x2, y2 }, walls);
  }
  drawNodes();
}

function drawNodes() {
  if (!state.site) return;
  const cov = $("layer-coverage"), marks = $("layer-nodes");
  cov.replaceChildren();
  marks.replaceChildren();
  for (const n of state.site.nodes) {
    const live = state.nodes.get(n.id);
    const st = live ? live.state : "never_seen";
    const [x, y] = P(n.pose.x_m, n.pose.y_m);
    el("circle", { class: "coverage", cx: x, cy: y, r: n.coverage_radius_m }, cov);
    const g = el("g", { class: "node", "data-node": n.id }, marks);
    const deg = (-n.pose.yaw_rad * 180) / Math.PI;
    el("polygon", {
      class: `node-mark ${st}`,
      points: "0.45,0 -0.3,0.3 -0.3,-0.3",
      transform: `translate(${x},${y}) rotate(${deg})`,
    }, g);
    const t = el("text", { class: "node-label", x: x, y: y - 0.5, "text-anchor": "middle" }, g);
    t.textContent = n.id;
  }
}

// Two-sigma ellipse of the position covariance (row-major 5×5: x, y first).
function sigmaEllipse(o) {
  const c = o.covariance;
  if (!c || c.length < 7) return null;
  const a = c[0], b = c[1], d = c[6];
  const tr = a + d, det = a * d - b * b;
  const disc = Math.sqrt(Math.max(0, (tr * tr) / 4 - det));
  const l1 = tr / 2 + disc, l2 = Math.max(0, tr / 2 - disc);
  if (!(l1 > 0) || !isFinite(l1)) return null;
  const angle = Math.atan2(l1 - a, b || 1e-12);
  return { rx: 2 * Math.sqrt(l1), ry: 2 * Math.sqrt(l2), deg: (-angle * 180) / Math.PI };
}

function drawTracks(world) {
  const layer = $("layer-tracks");
  const frag = document.createDocumentFragment();
  let people = 0, beds = 0, robots = 0;
  for (const o of world.objects) {
    if (o.class === "person") people++;
    else if (o.class === "bed") beds++;
    else if (o.class === "robot") robots++;
    const g = el("g", { class: `track ${o.class}`, "data-id": o.id, "data-class": o.class });
    if (o.trail.length > 1) el("polyline", { class: "trail", points: pts(o.trail) }, g);
    const [x, y] = P(o.x_m, o.y_m);
    const ahead = P(
      o.x_m + o.speed_mps * Math.cos(o.yaw_rad) * PREDICT_S,
      o.y_m + o.speed_mps * Math.sin(o.yaw_rad) * PREDICT_S,
    );
    if (o.speed_mps > 0.05) el("line", { class: "predicted", x1: x, y1: y, x2: ahead[0], y2: ahead[1] }, g);
    const s = sigmaEllipse(o);
    if (s && s.rx < 5) {
      el("ellipse", { class: "sigma", cx: x, cy: y, rx: s.rx, ry: s.ry, transform: `rotate(${s.deg} ${x} ${y})` }, g);
    }
    const deg = (-o.yaw_rad * 180) / Math.PI;
    if (o.shape && o.shape.kind === "box" && o.class !== "person") {
      const l = Math.max(o.shape.length_m, 0.3), w = Math.max(o.shape.width_m, 0.3);
      el("rect", {
        class: "body", x: -l / 2, y: -w / 2, width: l, height: w, rx: 0.08,
        transform: `translate(${x},${y}) rotate(${deg})`,
      }, g);
    } else {
      el("circle", { class: "body", cx: x, cy: y, r: 0.28 }, g);
    }
    const t = el("text", { class: "label", x: x + 0.35, y: y - 0.3 }, g);
    t.textContent = `${o.id}`;
    const title = el("title", {}, g);
    title.textContent = `${o.class} #${o.id}  (${o.x_m.toFixed(2)}, ${o.y_m.toFixed(2)}) m  ` +
      `${o.speed_mps.toFixed(2)} m/s  p(exist) ${o.existence_probability.toFixed(2)}  ` +
      `from ${o.source_node_ids.join(", ")}`;
    frag.appendChild(g);
  }
  layer.replaceChildren(frag);
  $("cycle").textContent = world.fusion_cycle;
  $("count").textContent = world.objects.length;
  $("people").textContent = people;
  $("beds").textContent = beds;
  $("robots").textContent = robots;
}

// ---------------------------------------------------------------- live link
function connect() {
  // EventSource cannot send headers: the token rides in the query.
  const auth = TOKEN ? `&access_token=${encodeURIComponent(TOKEN)}` : "";
  const url = `/api/v1/world/stream?trail=${TRAIL_POINTS}&rate_hz=${STREAM_RATE_HZ}${auth}`;
  const source = new EventSource(url);
  source.addEventListener("open", () => setLink("live", "live"));
  source.addEventListener("snapshot", (ev) => {
    state.world = JSON.parse(ev.data);
    state.lastEvent = Date.now();
    setLink("live", "live");
    drawTracks(state.world);
  });
  source.addEventListener("error", () => setLink("lost", "reconnecting…"));
}

function setLink(s, text) {
  const p = $("link");
  p.dataset.state = s;
  p.textContent = text;
}

// ---------------------------------------------------------------- tables
const ms = (s) => `${(s * 1000).toFixed(0)}`;

async function refreshNodes() {
  try {
    const r = await getJSON("/api/v1/nodes");
    const body = $("nodes").querySelector("tbody");
    body.replaceChildren();
    for (const n of r.nodes) {
      state.nodes.set(n.id, n);
      const tr = document.createElement("tr");
      tr.dataset.node = n.id;
      const cells = [
        n.id,
        n.state.replace("_", " "),
        n.delay.count ? `${ms(n.delay.p50_s)} / ${ms(n.delay.p99_s)}` : "–",
        n.processing.count ? ms(n.processing.p50_s) : "–",
        n.clock_offset.probes ? `${(n.clock_offset.offset_s * 1000).toFixed(1)} ± ${(n.clock_offset.uncertainty_s * 1000).toFixed(1)}` : "–",
        `${n.counters.lists_accepted}`,
      ];
      cells.forEach((c, i) => {
        const td = document.createElement("td");
        td.textContent = c;
        if (i === 1) td.className = `state-${n.state}`;
        tr.appendChild(td);
      });
      body.appendChild(tr);
    }
    drawNodes();
  } catch (e) {
    console.warn(e);
  }
}

async function refreshZones() {
  try {
    const r = await getJSON("/api/v1/zones");
    const body = $("occupancy-now").querySelector("tbody");
    body.replaceChildren();
    for (const z of r.zones) {
      const tr = document.createElement("tr");
      tr.dataset.zone = z.id;
      const c = z.occupancy.counts;
      const cap = z.capacity ? ` / ${z.capacity}` : "";
      for (const v of [z.name, `${z.occupancy.total}${cap}`, c.person ?? 0, c.bed ?? 0, c.robot ?? 0]) {
        const td = document.createElement("td");
        td.textContent = v;
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
  } catch (e) {
    console.warn(e);
  }
}

// ---------------------------------------------------------------- chart
async function refreshChart() {
  if (!state.site) return;
  const svg = $("occupancy-chart");
  const W = svg.clientWidth || 400, H = svg.clientHeight || 190;
  const m = { l: 28, r: 18, t: 8, b: 20 };
  const now = Date.now() / 1000;
  const from = now - 3600;
  const series = [];
  for (const z of state.site.zones) {
    try {
      const s = await getJSON(`/api/v1/zones/${encodeURIComponent(z.id)}/occupancy?from=-1h&bucket=${CHART_BUCKET}`);
      series.push({ zone: z, buckets: s.buckets.filter((b) => b.samples > 0), bucket_s: s.bucket_s });
    } catch (e) {
      console.warn(e);
    }
  }
  const ymax = Math.max(1, ...series.flatMap((s) => s.buckets.map((b) => b.total.max)));
  const X = (t) => m.l + ((t - from) / 3600) * (W - m.l - m.r);
  const Y = (v) => H - m.b - (v / ymax) * (H - m.t - m.b);
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.replaceChildren();
  el("line", { class: "axis", x1: m.l, y1: H - m.b, x2: W - m.r, y2: H - m.b }, svg);
  el("line", { class: "axis", x1: m.l, y1: m.t, x2: m.l, y2: H - m.b }, svg);
  for (const v of [0, Math.ceil(ymax / 2), ymax]) {
    const t = el("text", { class: "tick", x: m.l - 4, y: Y(v) + 3, "text-anchor": "end" }, svg);
    t.textContent = v;
  }
  for (let k = 0; k <= 6; k++) {
    const t = from + k * 600;
    const d = new Date(t * 1000);
    const label = el("text", { class: "tick", x: X(t), y: H - 5, "text-anchor": "middle" }, svg);
    label.textContent = `${String(d.getHours()).padStart(2, "0")}:${String(d.getMinutes()).padStart(2, "0")}`;
  }
  const legend = $("chart-legend");
  legend.replaceChildren();
  series.forEach((s, i) => {
    const colour = CHART_COLOURS[i % CHART_COLOURS.length];
    const mid = (b) => b.start_unix_ns / 1e9 + s.bucket_s / 2;
    if (s.buckets.length) {
      const top = s.buckets.map((b) => `${X(mid(b)).toFixed(1)},${Y(b.total.max).toFixed(1)}`);
      const bottom = s.buckets.slice().reverse().map((b) => `${X(mid(b)).toFixed(1)},${Y(b.total.min).toFixed(1)}`);
      el("polygon", { class: "band", fill: colour, points: top.concat(bottom).join(" ") }, svg);
      const line = s.buckets.map((b, k) => `${k ? "L" : "M"}${X(mid(b)).toFixed(1)},${Y(b.total.mean).toFixed(1)}`).join(" ");
      el("path", { class: "series", stroke: colour, d: line, "data-zone": s.zone.id, "data-points": s.buckets.length }, svg);
      // The newest bucket as a dot: a series of one point still shows.
      const last = s.buckets[s.buckets.length - 1];
      el("circle", { class: "latest", fill: colour, cx: X(mid(last)), cy: Y(last.total.mean), r: 3 }, svg);
    }
    const item = document.createElement("span");
    const sw = document.createElement("i");
    sw.className = "swatch";
    sw.style.background = colour;
    item.append(sw, s.zone.name);
    legend.appendChild(item);
  });
}

function tick() {
  $("clock").textContent = new Date().toLocaleTimeString();
  if (state.lastEvent && Date.now() - state.lastEvent > 3000) setLink("lost", "no data");
}

async function main() {
  try {
    state.site = await getJSON("/api/v1/site");
  } catch (e) {
    if (e.status === 401 || e.status === 403) {
      setLink("lost", "needs an operator token: open this page as /#token=…");
      return;
    }
    setLink("lost", "server unreachable");
    setTimeout(main, 2000);
    return;
  }
  drawSite(state.site);
  connect();
  refreshNodes();
  refreshZones();
  refreshChart();
  setInterval(refreshNodes, NODES_EVERY_MS);
  setInterval(refreshZones, ZONES_EVERY_MS);
  setInterval(refreshChart, CHART_EVERY_MS);
  setInterval(tick, 1000);
}

main();
