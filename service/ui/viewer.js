// CURVE session viewer. Plain script, no dependencies: it reads the API (/v1) with the key the
// user typed (kept in this tab's sessionStorage only) and draws with SVG.
//   GET /v1/sessions                       the tenant's sessions (the list)
//   GET /v1/sessions/{id}/graph            the window's graphs (boxes and kept edges per frame)
//   GET /v1/sessions/{id}/predictions      what each of those frames was answered (p, u)
// When it has drawn, <body data-state> is "ready" ("error" when a request failed), and
// <svg id="scene" data-frame-index> names the frame shown: the browser test waits for these.
"use strict";

const SVG_NS = "http://www.w3.org/2000/svg";
const KEY_ITEM = "curve-api-key";
// Relation types by colour (the legend's .type-N classes in viewer.css are the same colours).
const TYPE_COLOURS = [
  "#4e9af1", "#f1c40f", "#2ecc71", "#e74c3c", "#9b59b6", "#1abc9c", "#e67e22", "#ecf0f1",
];
const MIN_WIDTH = 1; // px: the edge of the smallest weight
const MAX_WIDTH = 8; // px: the edge of the frame's largest weight
// The API lives where the page does: ".../ui/sessions/x" reads ".../v1/...".
const API_BASE = location.pathname.slice(0, location.pathname.indexOf("/ui/"));

const $ = (id) => document.getElementById(id);
const view = { sessionId: null, graph: null, predictions: [] };

class ProblemError extends Error {
  constructor(status, problem) {
    const said = problem && problem.title ? `${problem.title}: ${problem.detail}` : "no details";
    super(`${status} ${said}`);
    this.status = status;
  }
}

function svg(name, attributes, parent) {
  const node = document.createElementNS(SVG_NS, name);
  for (const [key, value] of Object.entries(attributes || {})) node.setAttribute(key, value);
  if (parent) parent.appendChild(node);
  return node;
}

function titled(node, text) {
  svg("title", {}, node).textContent = text;
  return node;
}

async function api(path) {
  const headers = { Accept: "application/json" };
  const key = sessionStorage.getItem(KEY_ITEM);
  if (key) headers["X-API-Key"] = key;
  const response = await fetch(API_BASE + path, { headers, cache: "no-store" });
  const body = await response.json().catch(() => null);
  if (!response.ok) throw new ProblemError(response.status, body);
  return body;
}

function explain(error) {
  if (error.status === 401) return `${error.message}. Enter the API key above.`;
  return error.message;
}

function say(id, text, isError) {
  const node = $(id);
  node.textContent = text;
  node.classList.toggle("error", Boolean(isError));
}

function sessionFromAddress() {
  const match = location.pathname.match(/\/ui\/sessions\/([^/]+)$/);
  return match ? decodeURIComponent(match[1]) : null;
}

// ---------------------------------------------------------------------------- the list

async function loadList() {
  const list = $("session-list");
  try {
    const answer = await api("/v1/sessions?limit=100");
    list.replaceChildren();
    for (const session of answer.sessions) {
      const item = document.createElement("li");
      const link = document.createElement("a");
      link.href = `${API_BASE}/ui/sessions/${encodeURIComponent(session.session_id)}`;
      link.textContent = session.session_id;
      if (session.session_id === view.sessionId) link.setAttribute("aria-current", "page");
      const idle = document.createElement("span");
      idle.className = "idle";
      idle.textContent = `${session.idle_s.toFixed(0)} s idle`;
      item.append(link, idle);
      list.appendChild(item);
    }
    say("list-status", answer.sessions.length ? "" : "No live session: post frames first.");
  } catch (error) {
    list.replaceChildren();
    say("list-status", explain(error), true);
    throw error;
  }
}

// ---------------------------------------------------------------------------- the scene

function centre(bbox) {
  return [(bbox[0] + bbox[2]) / 2, (bbox[1] + bbox[3]) / 2];
}

function drawScene(frame) {
  const scene = $("scene");
  scene.replaceChildren();
  const { width, height } = frame.image;
  scene.setAttribute("viewBox", `0 0 ${width} ${height}`);
  scene.dataset.frameIndex = String(frame.frame_index);
  svg("rect", { class: "image", x: 0, y: 0, width, height }, scene);
  const byId = new Map(frame.nodes.map((node) => [node.id, node]));
  const boxes = svg("g", { id: "boxes" }, scene);
  const edges = svg("g", { id: "edges" }, scene);
  // Labels scale with the image (frames come in any size); the full name is each box's tooltip.
  const labels = svg("g", { id: "labels", "font-size": (Math.max(width, height) / 60).toFixed(2) },
    scene);
  for (const node of frame.nodes) {
    const [x1, y1, x2, y2] = node.bbox;
    const kind = node.anchor ? "box anchor" : "box";
    const name = node.anchor ? node.name : `${node.category} #${node.track_id ?? "-"}`;
    titled(svg("rect", {
      class: kind, "data-node-id": node.id, x: x1, y: y1,
      width: Math.max(x2 - x1, 1), height: Math.max(y2 - y1, 1),
    }, boxes), `node ${node.id}: ${name}`);
    svg("text", { class: node.anchor ? "label anchor" : "label", x: x1, y: y1, dy: "-0.25em" },
      labels).textContent = node.anchor ? `${node.id} ${node.name}` : String(node.id);
  }
  const heaviest = Math.max(...frame.edges.map((edge) => edge.weight), 1e-12);
  for (const edge of frame.edges) {
    const [x1, y1] = centre(byId.get(edge.source).bbox);
    const [x2, y2] = centre(byId.get(edge.target).bbox);
    const width = MIN_WIDTH + (MAX_WIDTH - MIN_WIDTH) * (edge.weight / heaviest);
    titled(svg("line", {
      class: "edge", x1, y1, x2, y2,
      stroke: TYPE_COLOURS[edge.type % TYPE_COLOURS.length],
      "stroke-width": width.toFixed(2), "vector-effect": "non-scaling-stroke",
      "data-source": edge.source, "data-target": edge.target, "data-type": edge.type,
      "data-weight": edge.weight,
    }, edges), `${edge.source} → ${edge.target}: type ${edge.type}, weight ` +
      `${edge.weight.toFixed(4)}, score ${edge.score.toFixed(3)}, sigma ${edge.sigma.toFixed(3)}`);
  }
  drawLegend(frame, heaviest);
}

function drawLegend(frame, heaviest) {
  const legend = $("legend");
  legend.replaceChildren(`${frame.nodes.length} nodes, ${frame.edges.length} kept edges; ` +
    `width ∝ weight (widest ${heaviest.toFixed(4)}); colour: relation type`);
  const types = [...new Set(frame.edges.map((edge) => edge.type))].sort((a, b) => a - b);
  for (const type of types) {
    const swatch = document.createElement("span");
    swatch.className = `swatch type-${type % TYPE_COLOURS.length}`;
    legend.append(swatch, `type ${type}`);
  }
}

// ---------------------------------------------------------------------------- risk over time

function drawChart(id, points, selected, floor) {
  const chart = $(id);
  chart.replaceChildren();
  const [left, right, top, bottom] = [48, 630, 10, 125];
  const top_value = Math.max(floor, ...points.map((p) => p.value)) * 1.15;
  const x = (k) => left + (points.length > 1 ? (k / (points.length - 1)) * (right - left) : 0);
  const y = (v) => bottom - (v / top_value) * (bottom - top);
  svg("line", { class: "axis", x1: left, y1: bottom, x2: right, y2: bottom }, chart);
  svg("line", { class: "axis", x1: left, y1: top, x2: left, y2: bottom }, chart);
  for (const value of [0, top_value / 2, top_value]) {
    svg("text", { class: "tick", x: left - 6, y: y(value) + 4, "text-anchor": "end" }, chart)
      .textContent = value.toFixed(value < 0.1 ? 3 : 2);
  }
  svg("polyline", {
    class: "series", points: points.map((p, k) => `${x(k)},${y(p.value)}`).join(" "),
  }, chart);
  points.forEach((p, k) => {
    titled(svg("circle", {
      class: k === selected ? "point selected" : "point", cx: x(k), cy: y(p.value), r: 5,
      "data-frame-index": p.frameIndex,
    }, chart), `frame ${p.frameIndex}: ${p.value.toFixed(4)}`);
    svg("text", { class: "tick", x: x(k), y: bottom + 16, "text-anchor": "middle" }, chart)
      .textContent = String(p.frameIndex);
  });
}

function drawRisk(selected) {
  const byIndex = new Map(view.predictions.map((p) => [p.frame_index, p]));
  const answered = view.graph.frames.map((f) => byIndex.get(f.frame_index)).filter(Boolean);
  const series = (key) => answered.map((p) => ({ frameIndex: p.frame_index, value: p[key] }));
  const at = answered.findIndex((p) => p.frame_index === view.graph.frames[selected].frame_index);
  drawChart("probability", series("collision_probability"), at, 0.05);
  drawChart("uncertainty", series("uncertainty"), at, 0.1);
  const shown = answered[at];
  $("summary").textContent = shown
    ? `frame ${shown.frame_index}: p = ${shown.collision_probability.toFixed(4)}, ` +
      `u = ${shown.uncertainty.toFixed(4)}, uncertain = ${shown.uncertain}`
    : "no prediction kept for this frame";
}

function showFrame(k) {
  const frame = view.graph.frames[k];
  $("frame-label").textContent =
    `${k + 1} of ${view.graph.frames.length} (frame_index ${frame.frame_index})`;
  drawScene(frame);
  drawRisk(k);
}

async function loadSession(sessionId) {
  $("session-heading").textContent = `Session ${sessionId}`;
  const path = `/v1/sessions/${encodeURIComponent(sessionId)}`;
  const [graph, predictions] = await Promise.all([api(`${path}/graph`), api(`${path}/predictions`)]);
  view.graph = graph;
  view.predictions = predictions.predictions;
  const slider = $("frame");
  slider.max = String(graph.frames.length - 1);
  slider.value = slider.max; // the latest frame first
  $("session").hidden = false;
  say("status", `${graph.window.frames} of ${graph.window.capacity} frames in the window; ` +
    `${graph.stats.avg_edges.toFixed(1)} kept edges per frame on average.`);
  showFrame(graph.frames.length - 1);
}

// ---------------------------------------------------------------------------- start

async function load() {
  document.body.dataset.state = "loading";
  view.sessionId = sessionFromAddress();
  try {
    await loadList();
    if (view.sessionId !== null) await loadSession(view.sessionId);
    document.body.dataset.state = "ready";
  } catch (error) {
    $("session").hidden = true;
    say("status", explain(error), true);
    document.body.dataset.state = "error";
  }
}

function start() {
  $("api-key").value = sessionStorage.getItem(KEY_ITEM) || "";
  $("key-form").addEventListener("submit", (event) => {
    event.preventDefault();
    const key = $("api-key").value.trim();
    if (key) sessionStorage.setItem(KEY_ITEM, key);
    else sessionStorage.removeItem(KEY_ITEM);
    load();
  });
  $("forget-key").addEventListener("click", () => {
    sessionStorage.removeItem(KEY_ITEM);
    $("api-key").value = "";
    load();
  });
  $("reload").addEventListener("click", load);
  $("frame").addEventListener("input", (event) => showFrame(Number(event.target.value)));
  load();
}

start();
