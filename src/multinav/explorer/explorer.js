// multinav explorer: episodes, controls and U-Attention logits of one scene, two controllers side by side.
// Served, it asks the API of multinav/explorer/server.py; exported, EXPLORER_DATA holds the episodes.
"use strict";

const STATIC = window.EXPLORER_DATA;
const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"];
const SIZE = 480;          // scene canvas, px
const CELL = 26;           // attention cell, px
const LIMIT = 2.5;         // attention colour range: the original viewer's grey map, -2.5..2.5
const $ = (id) => document.getElementById(id);
const colour = (i) => COLOURS[i % COLOURS.length];

const explorer = {
  catalog: null,           // {sets: {name: {group: [ids]}}, controllers: [{id, label}], footprint}
  scene: null,             // the scene the episodes start from: {states, targets, obstacles}
  source: null,            // {set, id}: the scenario the scene came from (its arena and step budget)
  edited: false,
  step: 0,
  panels: [],
};
window.explorer = explorer;

// ---------------------------------------------------------------------------------- messages, API
function say(text, error = false) {
  const box = $("message");
  box.textContent = text;
  box.className = error ? "error" : "";
}

async function api(path, body) {
  const options = body === undefined ? {} : {method: "POST", body: JSON.stringify(body),
                                            headers: {"Content-Type": "application/json"}};
  let response;
  try {
    response = await fetch(path, options);
  } catch (err) {
    throw new Error(`the server does not answer (${err.message})`);
  }
  const payload = await response.json().catch(() => ({error: `${response.status}: not JSON`}));
  if (!response.ok) throw new Error(payload.error || `${response.status}`);
  return payload;
}

// ----------------------------------------------------------------------------------------- panels
function makePanel(name) {
  const root = document.createElement("div");
  root.className = "panel";
  root.id = `panel-${name}`;
  root.innerHTML = `<h2></h2><div class="outcome"></div>
    <canvas class="scene" width="${SIZE}" height="${SIZE}"></canvas>
    <div><label>attention <select class="layer"></select></label></div>
    <canvas class="attention" width="10" height="10"></canvas>
    <table class="controls"><thead><tr><th>vehicle</th><th>pedal</th><th>steering</th><th>speed</th>
      <th>outcome</th></tr></thead><tbody></tbody></table>
    <table class="obstacles"><thead><tr><th>obstacle</th><th>radius</th></tr></thead><tbody></tbody></table>`;
  $("panels").appendChild(root);
  const panel = {name, root, episode: null, inspected: null, controller: null, filter: false,
                 canvas: root.querySelector("canvas.scene"), heat: root.querySelector("canvas.attention"),
                 layer: root.querySelector("select.layer")};
  panel.layer.addEventListener("change", () => draw(panel));
  attachEditing(panel);
  return panel;
}

function stateAt(panel, t) {
  // The vehicles' states the panel shows at step t: its episode's, or the edited scene's.
  if (panel.episode && !explorer.edited) {
    const states = panel.episode.states;
    return states[Math.min(t, states.length - 1)];
  }
  return explorer.scene.states;
}

function controlsAt(panel, t) {
  if (panel.inspected) return panel.inspected.controls;
  if (!panel.episode) return null;
  const controls = panel.episode.controls;
  return t < controls.length ? controls[t] : null;
}

function attentionAt(panel, t) {
  // (L, N, N + M) logits at step t, or null where the controller has no attention.
  if (panel.inspected) return panel.inspected.attention;
  if (!panel.episode || !panel.episode.attention) return null;
  const att = panel.episode.attention;
  return att[Math.min(t, att.length - 1)];
}

// ------------------------------------------------------------------------------------------ drawing
function view(panel) {
  // World -> pixel transform fitting the scene, its episode's paths and the targets, y up.
  const points = [];
  const scene = explorer.scene;
  scene.targets.forEach((p) => points.push(p));
  scene.obstacles.forEach((o) => { points.push([o[0] - o[2], o[1] - o[2]]); points.push([o[0] + o[2], o[1] + o[2]]); });
  const episodes = explorer.panels.map((p) => p.episode).filter((e) => e && !explorer.edited);
  episodes.forEach((e) => e.states.forEach((row) => row.forEach((s) => points.push(s))));
  scene.states.forEach((s) => points.push(s));
  const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
  const lo = [Math.min(...xs) - 4, Math.min(...ys) - 4], hi = [Math.max(...xs) + 4, Math.max(...ys) + 4];
  const span = Math.max(hi[0] - lo[0], hi[1] - lo[1], 10);
  const scale = SIZE / span;
  const cx = (lo[0] + hi[0]) / 2, cy = (lo[1] + hi[1]) / 2;
  return {
    scale,
    px: (x, y) => [SIZE / 2 + (x - cx) * scale, SIZE / 2 - (y - cy) * scale],
    world: (u, v) => [cx + (u - SIZE / 2) / scale, cy - (v - SIZE / 2) / scale],
  };
}
explorer.toPixel = (index, x, y) => view(explorer.panels[index]).px(x, y);

function rectangle(ctx, v, x, y, psi, length, width) {
  const [u, w] = v.px(x, y);
  ctx.save();
  ctx.translate(u, w);
  ctx.rotate(-psi);
  ctx.beginPath();
  ctx.rect(-length * v.scale / 2, -width * v.scale / 2, length * v.scale, width * v.scale);
  ctx.restore();
}

function drawScene(panel) {
  const ctx = panel.canvas.getContext("2d");
  const v = view(panel);
  const {length, width} = explorer.catalog.footprint;
  const t = explorer.step;
  ctx.clearRect(0, 0, SIZE, SIZE);
  ctx.fillStyle = "#fff";
  ctx.fillRect(0, 0, SIZE, SIZE);
  explorer.scene.obstacles.forEach((o, j) => {
    const [u, w] = v.px(o[0], o[1]);
    ctx.beginPath();
    ctx.arc(u, w, o[2] * v.scale, 0, 2 * Math.PI);
    ctx.fillStyle = "#b0bec5";
    ctx.fill();
    ctx.fillStyle = "#37474f";
    ctx.fillText(`o${j}`, u - 6, w + 4);
  });
  explorer.scene.targets.forEach((g, i) => {
    rectangle(ctx, v, g[0], g[1], g[2], length, width);
    ctx.setLineDash([4, 3]);
    ctx.strokeStyle = colour(i);
    ctx.lineWidth = 1.5;
    ctx.stroke();
    ctx.setLineDash([]);
  });
  const episode = explorer.edited ? null : panel.episode;
  if (episode) {
    episode.states[0].forEach((_, i) => {
      ctx.beginPath();
      episode.states.slice(0, t + 1).forEach((row, k) => {
        const [u, w] = v.px(row[i][0], row[i][1]);
        if (k === 0) ctx.moveTo(u, w); else ctx.lineTo(u, w);
      });
      ctx.strokeStyle = colour(i);
      ctx.lineWidth = 1;
      ctx.stroke();
    });
    ctx.fillStyle = "#d50000";
    episode.contacts.slice(0, t + 1).forEach((vehicles, k) => vehicles.forEach((i) => {
      const s = episode.states[k][i];
      const [u, w] = v.px(s[0], s[1]);
      ctx.beginPath();
      ctx.arc(u, w, 3, 0, 2 * Math.PI);
      ctx.fill();
    }));
  }
  stateAt(panel, t).forEach((s, i) => {
    rectangle(ctx, v, s[0], s[1], s[2], length, width);
    ctx.fillStyle = colour(i);
    ctx.fill();
    const [u, w] = v.px(s[0], s[1]);
    ctx.fillStyle = "#000";
    ctx.fillText(`v${i}`, u + 8, w - 8);
  });
}

function drawAttention(panel) {
  const ctx = panel.heat.getContext("2d");
  const layers = attentionAt(panel, explorer.step);
  if (!layers) {
    panel.heat.width = 260; panel.heat.height = 20;
    ctx.fillStyle = "#607d8b";
    ctx.fillText("no attention: this controller has no U-Attention layers", 0, 14);
    return;
  }
  const wanted = panel.layer.value;
  if (panel.layer.options.length !== layers.length + 1) {
    panel.layer.innerHTML = `<option value="mean">mean of ${layers.length} layers</option>` +
      layers.map((_, k) => `<option value="${k}">layer ${k + 1}</option>`).join("");
    panel.layer.value = wanted && wanted < layers.length ? wanted : "mean";
  }
  const n = layers[0].length, nodes = layers[0][0].length;
  const matrix = panel.layer.value === "mean"
    ? layers[0].map((row, i) => row.map((_, j) => layers.reduce((sum, l) => sum + l[i][j], 0) / layers.length))
    : layers[Number(panel.layer.value)];
  panel.heat.width = 30 + nodes * CELL; panel.heat.height = 20 + n * CELL;
  ctx.font = "11px system-ui";
  for (let j = 0; j < nodes; j++) {
    ctx.fillStyle = j < n ? colour(j) : "#78909c";
    ctx.fillText(j < n ? `v${j}` : `o${j - n}`, 30 + j * CELL + 6, 12);
  }
  matrix.forEach((row, i) => {
    ctx.fillStyle = colour(i);
    ctx.fillText(`v${i}`, 4, 20 + i * CELL + 16);
    row.forEach((value, j) => {
      const grey = Math.round(255 * Math.min(1, Math.max(0, (value + LIMIT) / (2 * LIMIT))));
      ctx.fillStyle = `rgb(${grey},${grey},${grey})`;
      ctx.fillRect(30 + j * CELL, 20 + i * CELL, CELL - 1, CELL - 1);
    });
  });
  panel.heat.dataset.matrix = JSON.stringify(matrix);
}

function fixed(x, digits = 3) { return x === null || x === undefined ? "–" : Number(x).toFixed(digits); }

function drawTables(panel) {
  const t = explorer.step;
  const controls = controlsAt(panel, t);
  const states = stateAt(panel, t);
  const episode = explorer.edited ? null : panel.episode;
  panel.root.querySelector("table.controls tbody").innerHTML = states.map((s, i) => {
    const c = controls ? controls[i] : [null, null];
    const outcome = episode ? (episode.success[i] ? "success" : episode.collided[i] ? "collided" : "not reached") : "";
    return `<tr data-vehicle="${i}"><td style="color:${colour(i)}">v${i}</td>
      <td class="pedal">${fixed(c[0])}</td><td class="steering">${fixed(c[1])}</td>
      <td><input class="speed" type="number" step="0.5" value="${fixed(s[3], 2)}" ${STATIC ? "disabled" : ""}></td>
      <td>${outcome}</td></tr>`;
  }).join("");
  panel.root.querySelector("table.obstacles tbody").innerHTML = explorer.scene.obstacles.map((o, j) =>
    `<tr data-obstacle="${j}"><td>o${j}</td><td><input class="radius" type="number" step="0.1" min="0.1"
      value="${fixed(o[2], 2)}" ${STATIC ? "disabled" : ""}></td></tr>`).join("");
  panel.root.querySelectorAll("input.speed").forEach((input) => input.addEventListener("change", () => {
    const i = Number(input.closest("tr").dataset.vehicle);
    edit(panel, (scene) => { scene.states[i][3] = Number(input.value); });
  }));
  panel.root.querySelectorAll("input.radius").forEach((input) => input.addEventListener("change", () => {
    const j = Number(input.closest("tr").dataset.obstacle);
    edit(panel, (scene) => { scene.obstacles[j][2] = Number(input.value); });
  }));
}

function draw(panel) {
  const label = explorer.catalog.controllers.find((c) => c.id === panel.controller)?.label || panel.controller;
  panel.root.querySelector("h2").textContent = `${panel.name}: ${label}${panel.filter ? " + safety filter" : ""}`;
  const e = panel.episode;
  panel.root.querySelector(".outcome").textContent = explorer.edited
    ? "edited state: controls and attention recomputed; Run replays from here"
    : e ? `${e.success.filter(Boolean).length} / ${e.success.length} succeed, ` +
          `${e.collided.filter(Boolean).length} collided, ${e.steps} steps${e.stopped ? "" : " (out of steps)"}`
        : "";
  drawScene(panel);
  drawAttention(panel);
  drawTables(panel);
}

function drawAll() {
  const steps = Math.max(0, ...explorer.panels.map((p) => (p.episode && !explorer.edited ? p.episode.steps : 0)));
  $("step").max = steps;
  if (explorer.step > steps) explorer.step = steps;
  $("step").value = explorer.step;
  $("step-label").textContent = `step ${explorer.step} / ${steps}`;
  explorer.panels.forEach(draw);
}

// ------------------------------------------------------------------------------------------ editing
function nearest(panel, u, w) {
  // What lies under pixel (u, w): a vehicle, a target or an obstacle, nearest first.
  const v = view(panel);
  const [x, y] = v.world(u, w);
  const hits = [];
  stateAt(panel, explorer.step).forEach((s, i) => hits.push({kind: "vehicle", i, d: Math.hypot(s[0] - x, s[1] - y)}));
  explorer.scene.targets.forEach((g, i) => hits.push({kind: "target", i, d: Math.hypot(g[0] - x, g[1] - y)}));
  explorer.scene.obstacles.forEach((o, i) => hits.push({kind: "obstacle", i, d: Math.max(0, Math.hypot(o[0] - x, o[1] - y) - o[2])}));
  hits.sort((a, b) => a.d - b.d);
  return hits.length && hits[0].d < 2.0 ? hits[0] : null;
}

function startEdit(panel) {
  // The state shown becomes the scene (a deep copy) before the first change of an edit.
  if (!explorer.edited) {
    explorer.scene = {states: stateAt(panel, explorer.step).map((s) => s.slice()),
                      targets: explorer.scene.targets.map((g) => g.slice()),
                      obstacles: explorer.scene.obstacles.map((o) => o.slice())};
    explorer.edited = true;
    explorer.step = 0;
  }
}

function edit(panel, change) {
  if (STATIC) { say("Editing needs the server: run `multinav explore`."); return; }
  startEdit(panel);
  change(explorer.scene);
  drawAll();
  inspectAll();
}

function attachEditing(panel) {
  let drag = null;
  const at = (event) => {
    const box = panel.canvas.getBoundingClientRect();
    return [event.clientX - box.left, event.clientY - box.top];
  };
  const rows = (kind) => ({vehicle: explorer.scene.states, target: explorer.scene.targets,
                           obstacle: explorer.scene.obstacles})[kind];
  panel.canvas.addEventListener("pointerdown", (event) => {
    if (STATIC || !explorer.scene) return;
    const hit = nearest(panel, ...at(event));
    if (!hit) return;
    startEdit(panel);
    drag = {...hit, rotate: event.shiftKey && hit.kind !== "obstacle"};
    panel.canvas.setPointerCapture(event.pointerId);
  });
  panel.canvas.addEventListener("pointermove", (event) => {
    if (!drag) return;
    const [x, y] = view(panel).world(...at(event));
    const row = rows(drag.kind)[drag.i];
    if (drag.rotate) row[2] = Math.atan2(y - row[1], x - row[0]);
    else { row[0] = x; row[1] = y; }
    drawAll();
  });
  const finish = () => { if (drag) { drag = null; drawAll(); inspectAll(); } };
  panel.canvas.addEventListener("pointerup", finish);
  panel.canvas.addEventListener("pointercancel", finish);
  panel.canvas.addEventListener("wheel", (event) => {
    if (STATIC || !explorer.scene) return;
    const hit = nearest(panel, ...at(event));
    if (!hit) return;
    event.preventDefault();
    const notch = event.deltaY < 0 ? 1 : -1;
    edit(panel, (scene) => {
      if (hit.kind === "obstacle") scene.obstacles[hit.i][2] = Math.max(0.1, scene.obstacles[hit.i][2] + 0.1 * notch);
      else rows(hit.kind)[hit.i][2] += 0.1 * notch;
    });
  }, {passive: false});
}

let inspecting = 0;
async function inspectAll() {
  // Controls and attention of every panel's controller at the edited scene, on the spot.
  const ticket = ++inspecting;
  try {
    const answers = await Promise.all(explorer.panels.map((p) => api("/api/inspect", request(p))));
    if (ticket !== inspecting) return;  // a later edit is on its way
    explorer.panels.forEach((p, k) => { p.inspected = answers[k]; });
    say("");
  } catch (err) {
    say(err.message, true);
    explorer.panels.forEach((p) => { p.inspected = null; });
  }
  drawAll();
  document.body.dataset.inspected = String(ticket);
}

function request(panel) {
  return {set: explorer.source.set, id: explorer.source.id, controller: panel.controller, filter: panel.filter,
          scene: explorer.edited ? explorer.scene : null};
}

// ----------------------------------------------------------------------------------------- running
async function run() {
  readChoices();
  say("running…");
  document.body.dataset.ready = "false";
  try {
    if (STATIC) {
      const runs = STATIC.episodes[explorer.source.id].runs;
      explorer.panels.forEach((p) => {
        const key = p.controller + (p.filter ? "+filter" : "");
        if (!(key in runs)) throw new Error(`this export holds no episode of ${key} on ${explorer.source.id}`);
        p.episode = runs[key];
      });
    } else {
      const answers = await Promise.all(explorer.panels.map((p) => api("/api/episode", request(p))));
      explorer.panels.forEach((p, k) => { p.episode = answers[k]; });
      explorer.scene = answers[0].scene;
    }
    explorer.panels.forEach((p) => { p.inspected = null; });
    explorer.edited = false;
    explorer.step = 0;
    say("");
  } catch (err) {
    say(err.message, true);
  }
  drawAll();
  document.body.dataset.ready = "true";
}

function readChoices() {
  const choices = [["a", $("controller-a").value, $("filter-a").checked],
                   ["b", $("controller-b").value, $("filter-b").checked]].filter((c) => c[1] !== "");
  while (explorer.panels.length > choices.length) explorer.panels.pop().root.remove();
  choices.forEach(([name, controller, filter], k) => {
    if (!explorer.panels[k]) explorer.panels.push(makePanel(name.toUpperCase()));
    Object.assign(explorer.panels[k], {controller, filter});
  });
}

async function loadScenario() {
  const set = $("set").value, id = $("scenario").value;
  if (!id) return;
  try {
    const answer = STATIC ? STATIC.episodes[id] : await api(`/api/scenario?set=${encodeURIComponent(set)}&id=${encodeURIComponent(id)}`);
    explorer.scene = answer.scene;
    explorer.source = {set, id};
    explorer.edited = false;
    explorer.panels.forEach((p) => { p.episode = null; p.inspected = null; });
    await run();
  } catch (err) {
    say(err.message, true);
  }
}

// --------------------------------------------------------------------------------------- selectors
function fill(select, options, value) {
  select.innerHTML = options.map(([v, label]) => `<option value="${v}">${label}</option>`).join("");
  if (value !== undefined && options.some(([v]) => v === value)) select.value = value;
}

function fillGroups() {
  const groups = explorer.catalog.sets[$("set").value] || {};
  fill($("group"), Object.keys(groups).map((g) => [g, g]));
  fillScenarios();
}

function fillScenarios() {
  const ids = (explorer.catalog.sets[$("set").value] || {})[$("group").value] || [];
  fill($("scenario"), ids.map((id) => [id, id]));
}

async function start() {
  try {
    explorer.catalog = STATIC ? STATIC.catalog : await api("/api/catalog");
  } catch (err) {
    say(err.message, true);
    return;
  }
  const sets = Object.keys(explorer.catalog.sets);
  if (!sets.length) { say("this run has no scenario set: run its sample stage", true); return; }
  fill($("set"), sets.map((s) => [s, s]));
  const controllers = explorer.catalog.controllers.map((c) => [c.id, c.label]);
  fill($("controller-a"), controllers, explorer.catalog.first || "original");
  fill($("controller-b"), [["", "(none)"], ...controllers], explorer.catalog.second || "");
  fillGroups();
  if (explorer.catalog.group) { $("group").value = explorer.catalog.group; fillScenarios(); }
  if (STATIC) {
    $("hint").textContent = "A static export: its scenarios and controllers only, no editing (run `multinav explore` for that).";
    ["filter-a", "filter-b"].forEach((id) => { $(id).disabled = !explorer.catalog.filtered; });
  }
  $("set").addEventListener("change", () => { fillGroups(); loadScenario(); });
  $("group").addEventListener("change", () => { fillScenarios(); loadScenario(); });
  $("scenario").addEventListener("change", loadScenario);
  $("run").addEventListener("click", run);
  $("step").addEventListener("input", () => { explorer.step = Number($("step").value); drawAll(); });
  let timer = null;
  $("play").addEventListener("click", () => {
    if (timer) { clearInterval(timer); timer = null; return; }
    timer = setInterval(() => {
      if (explorer.step >= Number($("step").max)) { clearInterval(timer); timer = null; return; }
      explorer.step += 1;
      drawAll();
    }, 100);
  });
  readChoices();
  await loadScenario();
}

start();
