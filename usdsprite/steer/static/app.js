// usdsprite steer: scrub a remap, see why each frame was chosen, pin, exclude, weigh,
// re-match, undo and redo, save the steering and approve. Everything is served by the
// local server that printed this page's address; nothing comes from the network.
"use strict";

// the token made when steer started: it came in this page's address, every request sends it
const TOKEN = new URLSearchParams(window.location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const SOURCE = "#50dc50", TARGET = "#e65aff", CHANGED = "rgba(255, 210, 60, 0.35)";

const app = {
  S: null,          // /api/state: skeletons, source frames, the remap on disk
  steer: null,      // the steering being edited (sent with every request)
  history: [],      // [{steer, result}]: the states re-matched, for undo and redo
  at: 0,            // the state shown
  saved: 0,         // the state that is on disk
  dirty: false,     // steering edited since the state shown was matched
  i: 0,             // target position shown
  why: null,        // /api/why of the frame shown
  frameTimes: [],   // milliseconds from asking for a frame to its image drawn
};
window.steer = app;

const copy = (x) => JSON.parse(JSON.stringify(x));
const result = () => app.history[app.at].result;

function status(text, error = false) {
  $("status").textContent = text;
  $("status").className = error ? "error" : "";
}

async function call(path, body) {
  const opts = body === undefined ? { headers: { "X-Usdsprite-Token": TOKEN } } : {
    method: "POST", body: JSON.stringify(body),
    headers: { "Content-Type": "application/json", "X-Usdsprite-Token": TOKEN } };
  const r = await fetch(path, opts);
  const doc = await r.json();
  if (!r.ok) throw new Error(doc.error || r.statusText);
  return doc;
}

// --- names of source frames ------------------------------------------------------------
const several = () => app.S.takes.length > 1;
function sourceName(index) {
  const f = app.S.source.frame[index];
  return several() ? `${app.S.takes[app.S.source.take[index]]}:${f}` : `${f}`;
}
function withTake(list, index) {  // a pin's or exclude's take, named against several takes
  return several() ? list.concat([app.S.takes[app.S.source.take[index]]]) : list;
}

// --- drawing ---------------------------------------------------------------------------
function box(pos) {
  const ok = pos.filter((p) => p[0] > -1e3);
  if (!ok.length) return [0, 0, 1, 1];
  const xs = ok.map((p) => p[0]), ys = ok.map((p) => p[1]);
  return [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)];
}

function skeleton(ctx, pos, colour, k, ox, oy, width = 2) {
  ctx.strokeStyle = colour; ctx.fillStyle = colour; ctx.lineWidth = width;
  for (const [a, b] of app.S.limbs) {
    if (pos[a][0] < -1e3 || pos[b][0] < -1e3) continue;
    ctx.beginPath();
    ctx.moveTo(pos[a][0] * k + ox, pos[a][1] * k + oy);
    ctx.lineTo(pos[b][0] * k + ox, pos[b][1] * k + oy);
    ctx.stroke();
  }
  for (const p of pos) {
    if (p[0] < -1e3) continue;
    ctx.beginPath(); ctx.arc(p[0] * k + ox, p[1] * k + oy, width + 1, 0, 7); ctx.fill();
  }
}

function fitted(pos, w, h, margin = 0.15) {  // scale and offset putting pos's box in w x h
  const [x0, y0, x1, y1] = box(pos);
  const bw = Math.max(x1 - x0, 1), bh = Math.max(y1 - y0, 1);
  const k = Math.min(w / bw, h / bh) * (1 - 2 * margin);
  return [k, w / 2 - k * (x0 + x1) / 2, h / 2 - k * (y0 + y1) / 2];
}

function drawTarget() {
  const c = $("targetView"), ctx = c.getContext("2d");
  ctx.fillStyle = "#111"; ctx.fillRect(0, 0, c.width, c.height);
  const pos = app.S.target.positions[app.i];
  const [k, ox, oy] = fitted(pos, c.width, c.height);
  skeleton(ctx, pos, TARGET, k, ox, oy, 3);
}

function imageFit(w, h) {  // (scale, x, y) of a w x h image contained in the source panel
  const c = $("sourceView"), k = Math.min(c.width / w, c.height / h);
  return [k, (c.width - k * w) / 2, (c.height - k * h) / 2];
}

function drawSource() {  // the frame shown, the source skeleton and the target's laid over it
  const c = $("sourceView"), ctx = c.getContext("2d");
  ctx.fillStyle = "#000"; ctx.fillRect(0, 0, c.width, c.height);
  if (app.bitmap) {
    const [k, ox, oy] = imageFit(app.bitmap.width, app.bitmap.height);
    ctx.drawImage(app.bitmap, ox, oy, app.bitmap.width * k, app.bitmap.height * k);
  }
  if (!app.why || app.why.i !== app.i || app.shownKind === "sprite") return;
  const [k, ox, oy] = imageFit(...app.S.source.image_size);
  const spos = app.why.pick.positions;
  skeleton(ctx, spos, SOURCE, k, ox, oy, 2);
  // the target's skeleton laid over it, by centre and size (not rotated: directions count)
  const tpos = app.S.target.positions[app.i];
  const [sx0, sy0, sx1, sy1] = box(spos), [tx0, ty0, tx1, ty1] = box(tpos);
  const q = Math.max(sy1 - sy0, 1) / Math.max(ty1 - ty0, 1);
  const moved = tpos.map((p) => p[0] < -1e3 ? p :
    [(p[0] - (tx0 + tx1) / 2) * q + (sx0 + sx1) / 2, (p[1] - (ty0 + ty1) / 2) * q + (sy0 + sy1) / 2]);
  ctx.globalAlpha = 0.7; skeleton(ctx, moved, TARGET, k, ox, oy, 1); ctx.globalAlpha = 1;
}

function showFrame() {
  clearTimeout(candidateTimer);
  const n = app.S.target.frames.length;
  app.i = Math.max(0, Math.min(n - 1, app.i));
  $("scrub").value = app.i;
  $("frameNo").textContent = app.S.target.frames[app.i];
  const res = result(), pick = res.picks[app.i];
  $("pickName").textContent = sourceName(pick);
  $("pickCost").textContent = res.cost[app.i].toFixed(2) +
    (res.degrees ? ` = ${res.degrees[app.i].toFixed(1)}° off` : "");
  drawTarget();
  loadFrame(app.i, pick);
  drawPlots();
  askWhy();
}

// the frame through fetch: the server says whether it is the rendered sprite or the footage
let frameAsked = 0, frameUrl = "";
async function loadFrame(i, pick) {
  const url = `/api/frame/${i}/${pick}.jpg`;
  if (url === frameUrl) return;
  frameUrl = url;
  const ticket = ++frameAsked, asked = performance.now();
  try {
    const r = await fetch(url, { headers: { "X-Usdsprite-Token": TOKEN } });
    if (!r.ok) throw new Error(`frame ${app.S.target.frames[i]}: ${r.status}`);
    const kind = r.headers.get("X-Usdsprite-Shown");
    const bitmap = await createImageBitmap(await r.blob());  // decoded off the page's thread
    if (ticket !== frameAsked) return;  // a later frame was asked for meanwhile
    if (app.bitmap) app.bitmap.close();
    app.bitmap = bitmap;
    app.shownKind = kind;
    $("shownFrom").textContent = kind === "sprite" ? "(rendered)" : "(footage as filmed)";
    drawSource();
    app.frameTimes.push(performance.now() - asked);
  } catch (e) { status(e.message, true); }
}

let whyAsked = 0;
async function askWhy() {
  const ticket = ++whyAsked, i = app.i;
  try {
    const doc = await call("/api/why", { ...app.steer, i, pick: result().picks[i] });
    if (ticket !== whyAsked) return;  // a later frame was asked for meanwhile
    app.why = doc;
    showWhy();
    drawSource();
  } catch (e) { status(`why: ${e.message}`, true); }
}

function showWhy() {
  const w = app.why;
  $("split").replaceChildren(...w.split.map(([name, cost]) => {
    const li = document.createElement("li");
    li.textContent = `${name}: ${cost.toFixed(3)}`;
    return li;
  }));
  const shown = w.candidates.map((c) => candidate(c));
  $("candidates").replaceChildren(...shown);
  clearTimeout(candidateTimer);
  candidateTimer = setTimeout(() => shown.forEach((div) => div.picture()), CANDIDATES_AFTER_MS);
}

// the candidates' pictures wait until the page rests on a frame: while scrubbing, the
// server's time goes to the frames shown
const CANDIDATES_AFTER_MS = 250;
let candidateTimer = 0;

function candidate(c) {
  const div = document.createElement("div");
  div.className = "candidate" + (c.index === result().picks[app.i] ? " chosen" : "");
  div.dataset.index = c.index;
  div.title = `pin target ${app.S.target.frames[app.i]} to source ${sourceName(c.index)}`;
  const cv = document.createElement("canvas");
  cv.width = 96; cv.height = 128;
  const ctx = cv.getContext("2d"), [k, ox, oy] = fitted(c.positions, cv.width, cv.height, 0.08);
  ctx.fillStyle = "#000"; ctx.fillRect(0, 0, cv.width, cv.height);
  skeleton(ctx, c.positions, SOURCE, k, ox, oy, 1);
  div.picture = () => {  // cropped to the figure, its skeleton over it
    const img = new Image();
    img.onload = () => {
      const k0 = img.naturalWidth / app.S.source.image_size[0];
      ctx.drawImage(img, ox, oy, img.naturalWidth * k / k0, img.naturalHeight * k / k0);
      skeleton(ctx, c.positions, SOURCE, k, ox, oy, 1);
    };
    img.src = `/api/source/${c.index}.jpg?token=${encodeURIComponent(TOKEN)}`;
  };
  const label = document.createElement("div");
  label.textContent = `${sourceName(c.index)} · ${c.cost.toFixed(2)}` +
    (c.degrees !== null ? ` · ${c.degrees.toFixed(0)}°` : "");
  div.append(cv, label);
  div.onclick = () => pin(app.S.target.frames[app.i], c.index);
  return div;
}

// --- plots -----------------------------------------------------------------------------
const PAD = { l: 46, r: 8, t: 8, b: 18 };
function plotX(c, i) { return PAD.l + (c.width - PAD.l - PAD.r) * (i + 0.5) / app.S.target.frames.length; }
function plotY(c, v, lo, hi) { return c.height - PAD.b - (c.height - PAD.t - PAD.b) * (v - lo) / Math.max(hi - lo, 1e-9); }

function changedFrames() {
  if (app.at === 0) return [];
  const a = app.history[app.at - 1].result.picks, b = result().picks;
  return b.map((p, i) => p !== a[i] ? i : -1).filter((i) => i >= 0);
}

function drawPlots() {
  const n = app.S.source.frame.length, res = result(), changed = changedFrames();
  const c = $("pickPlot"), ctx = c.getContext("2d");
  ctx.fillStyle = "#151515"; ctx.fillRect(0, 0, c.width, c.height);
  const y = (v) => plotY(c, v, -0.5, n - 0.5), dx = (c.width - PAD.l - PAD.r) / res.picks.length;
  // takes as bands, excluded source frames in red
  app.S.takes.forEach((name, k) => {
    const idx = app.S.source.take.map((t, j) => t === k ? j : -1).filter((j) => j >= 0);
    ctx.fillStyle = k % 2 ? "#1c1c24" : "#181818";
    ctx.fillRect(PAD.l, y(idx[idx.length - 1] + 0.5), c.width - PAD.l - PAD.r, y(idx[0] - 0.5) - y(idx[idx.length - 1] + 0.5));
    ctx.fillStyle = "#aaa"; ctx.font = "11px sans-serif";
    if (several()) ctx.fillText(name, PAD.l + 4, y(idx[idx.length - 1]) + 10);
  });
  for (const e of app.steer.exclude) {
    const k = e.length > 2 ? app.S.takes.indexOf(e[2]) : 0;
    const idx = app.S.source.frame.map((f, j) => app.S.source.take[j] === k && f >= e[0] && f <= e[1] ? j : -1).filter((j) => j >= 0);
    if (!idx.length) continue;
    ctx.fillStyle = "rgba(230, 60, 60, 0.3)";
    ctx.fillRect(PAD.l, y(idx[idx.length - 1] + 0.5), c.width - PAD.l - PAD.r, y(idx[0] - 0.5) - y(idx[idx.length - 1] + 0.5));
  }
  ctx.fillStyle = CHANGED;
  for (const i of changed) ctx.fillRect(plotX(c, i) - dx / 2, PAD.t, dx, c.height - PAD.t - PAD.b);
  if (app.at > 0) line(ctx, app.history[app.at - 1].result.picks, (i) => plotX(c, i), y, "#777", 1);
  line(ctx, res.picks, (i) => plotX(c, i), y, "#6cf", 2);
  ctx.fillStyle = "#fa3";
  for (const p of app.steer.pins) {
    const i = app.S.target.frames.indexOf(p[0]);
    const k = p.length > 2 ? app.S.takes.indexOf(p[2]) : 0;
    const j = app.S.source.frame.findIndex((f, jj) => f === p[1] && app.S.source.take[jj] === k);
    if (i < 0 || j < 0) continue;
    ctx.beginPath(); ctx.arc(plotX(c, i), y(j), 5, 0, 7); ctx.fill();
  }
  axes(ctx, c, "source", sourceName(0), sourceName(n - 1));
  cursor(ctx, c);
  // cost (or degrees off) under it
  const c2 = $("costPlot"), ctx2 = c2.getContext("2d");
  ctx2.fillStyle = "#151515"; ctx2.fillRect(0, 0, c2.width, c2.height);
  const values = res.degrees || res.cost, hi = Math.max(...values, 1e-6);
  ctx2.fillStyle = CHANGED;
  for (const i of changed) ctx2.fillRect(plotX(c2, i) - dx / 2, PAD.t, dx, c2.height - PAD.t - PAD.b);
  line(ctx2, values, (i) => plotX(c2, i), (v) => plotY(c2, v, 0, hi), "#e9a", 1.5);
  axes(ctx2, c2, res.degrees ? "degrees off" : "cost", "0", hi.toFixed(1));
  cursor(ctx2, c2);
  const cnt = res.counts;
  $("counts").textContent = `${res.picks.length} frames, ${cnt.jumps} jumps, longest freeze ` +
    `${cnt.longest_freeze}, ${cnt.stutters} stutters` + (changed.length ? `; ${changed.length} changed` : "");
}

function line(ctx, values, fx, fy, colour, width) {
  ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
  values.forEach((v, i) => i ? ctx.lineTo(fx(i), fy(v)) : ctx.moveTo(fx(i), fy(v)));
  ctx.stroke();
}

function axes(ctx, c, label, lo, hi) {
  ctx.fillStyle = "#bbb"; ctx.font = "11px sans-serif";
  ctx.fillText(hi, 2, PAD.t + 10); ctx.fillText(lo, 2, c.height - PAD.b);
  ctx.fillText(label, 2, c.height / 2);
  const f = app.S.target.frames;
  ctx.fillText(f[0], PAD.l, c.height - 4);
  ctx.fillText(f[f.length - 1], c.width - PAD.r - 30, c.height - 4);
}

function cursor(ctx, c) {
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 1; ctx.beginPath();
  ctx.moveTo(plotX(c, app.i), PAD.t); ctx.lineTo(plotX(c, app.i), c.height - PAD.b); ctx.stroke();
}

function plotPoint(ev) {  // (target position, library index) under the pointer
  const c = $("pickPlot"), r = c.getBoundingClientRect();
  const x = (ev.clientX - r.left) * c.width / r.width, yy = (ev.clientY - r.top) * c.height / r.height;
  const n = app.S.target.frames.length, m = app.S.source.frame.length;
  const i = Math.round((x - PAD.l) / (c.width - PAD.l - PAD.r) * n - 0.5);
  const j = Math.round((c.height - PAD.b - yy) / (c.height - PAD.t - PAD.b) * m - 0.5);
  return [Math.max(0, Math.min(n - 1, i)), Math.max(0, Math.min(m - 1, j)), ev.clientY];
}

let drag = null;
$("pickPlot").addEventListener("mousedown", (ev) => { drag = plotPoint(ev); });
$("pickPlot").addEventListener("mouseup", (ev) => {
  if (!drag) return;
  const [i0, j0, y0] = drag, [, j1, y1] = plotPoint(ev);
  drag = null;
  if (Math.abs(y1 - y0) < 4) return pin(app.S.target.frames[i0], j0);  // screen pixels: a click
  // a drag: the source range under it, inside the take it started in
  const k = app.S.source.take[j0];
  const within = (j) => app.S.source.take[j] === k;
  let a = Math.min(j0, j1), b = Math.max(j0, j1);
  while (!within(a)) a++;
  while (!within(b)) b--;
  exclude(app.S.source.frame[a], app.S.source.frame[b], j0);
});

// --- editing the steering ---------------------------------------------------------------
function edited(text) {
  app.dirty = true;
  status(`${text}: press Re-match`);
  showSteering();
  drawPlots();
}

function pin(targetFrame, index) {
  app.steer.pins = app.steer.pins.filter((p) => p[0] !== targetFrame);
  app.steer.pins.push(withTake([targetFrame, app.S.source.frame[index]], index));
  app.steer.pins.sort((a, b) => a[0] - b[0]);
  edited(`pinned ${targetFrame} to ${sourceName(index)}`);
}

function exclude(first, last, index) {
  app.steer.exclude.push(withTake([first, last], index));
  edited(`excluded ${several() ? app.S.takes[app.S.source.take[index]] + ":" : ""}${first}-${last}`);
}

function showSteering() {
  const item = (text, remove) => {
    const li = document.createElement("li");
    li.textContent = text;
    const b = document.createElement("button");
    b.textContent = "remove"; b.onclick = remove;
    li.append(b);
    return li;
  };
  $("pins").replaceChildren(...app.steer.pins.map((p, n) => item(
    `${p[0]} = ${p.length > 2 ? p[2] + ":" : ""}${p[1]}`,
    () => { app.steer.pins.splice(n, 1); edited("pin removed"); })));
  $("excludes").replaceChildren(...app.steer.exclude.map((e, n) => item(
    `${e.length > 2 ? e[2] + ":" : ""}${e[0]}-${e[1]}`,
    () => { app.steer.exclude.splice(n, 1); edited("exclude removed"); })));
  const s = app.steer.settings;
  $("jump").value = s.jump_penalty; $("jumpOut").textContent = s.jump_penalty.toFixed(2);
  $("freeze").value = s.freeze_penalty; $("freezeOut").textContent = s.freeze_penalty.toFixed(2);
  const weights = Object.fromEntries(app.steer.joint_weights);
  for (const input of document.querySelectorAll("#weights input")) {
    const w = weights[input.dataset.joint] ?? 1;
    input.value = w;
    input.nextElementSibling.textContent = (+w).toFixed(1);
  }
  const onDisk = app.at === app.saved && !app.dirty;
  $("undo").disabled = app.at === 0;
  $("redo").disabled = app.at === app.history.length - 1;
  $("save").disabled = app.dirty;
  $("approve").disabled = !onDisk;
}

function makeWeights() {
  $("weights").replaceChildren(...app.S.joints.map((name) => {
    const label = document.createElement("label");
    const input = document.createElement("input");
    Object.assign(input, { type: "range", min: 0, max: app.S.limits.weight, step: 0.1 });
    input.dataset.joint = name;
    const out = document.createElement("output");
    input.oninput = () => {
      const w = +input.value;
      app.steer.joint_weights = app.steer.joint_weights.filter((x) => x[0] !== name);
      if (w !== 1) app.steer.joint_weights.push([name, w]);
      edited(`weight of ${name} ${w.toFixed(1)}`);
    };
    label.append(`${name} `, input, out);
    return label;
  }));
}

for (const [id, key] of [["jump", "jump_penalty"], ["freeze", "freeze_penalty"]]) {
  $(id).oninput = () => { app.steer.settings[key] = +$(id).value; edited(`${key} ${(+$(id).value).toFixed(2)}`); };
}

// --- re-match, undo, redo, save, approve ------------------------------------------------
$("rematch").onclick = async () => {
  status("matching...");
  const asked = copy(app.steer), started = performance.now();
  try {
    const res = await call("/api/rematch", asked);
    app.history = app.history.slice(0, app.at + 1);
    app.history.push({ steer: asked, result: res });
    app.at = app.history.length - 1;
    app.dirty = false;
    const n = changedFrames().length;
    status(`re-matched in ${((performance.now() - started) / 1000).toFixed(2)} s: ${n} frames changed`);
    showSteering(); showFrame();
  } catch (e) { status(`not re-matched: ${e.message}`, true); }
};

function step(to) {
  app.at = to;
  app.steer = copy(app.history[to].steer);
  app.dirty = false;
  showSteering(); showFrame();
  status(to === app.saved ? "the saved state" : `state ${to + 1} of ${app.history.length}`);
}
$("undo").onclick = () => app.at > 0 && step(app.at - 1);
$("redo").onclick = () => app.at < app.history.length - 1 && step(app.at + 1);

$("save").onclick = async () => {
  status("saving...");
  try {
    const doc = await call("/api/save", { ...app.steer, revision: app.S.revision });
    app.S.revision = doc.revision;
    app.saved = app.at;
    showApproval(null);
    status(`saved ${doc.saved.join(", ")}; the farm remakes it with: ${doc.command}`);
    showSteering();
  } catch (e) { status(`not saved: ${e.message}`, true); }
};

$("approve").onclick = async () => {
  try {
    const doc = await call("/api/approve", { revision: app.S.revision });
    app.S.revision = doc.revision;
    showApproval(doc.approval);
    status(`approved by ${doc.approval.by}`);
  } catch (e) { status(`not approved: ${e.message}`, true); }
};

function showApproval(a) {
  $("approval").className = a && a.holds ? "" : "none";
  $("approval").textContent = !a ? "not approved" : a.holds ? `approved by ${a.by}, ${a.at}`
    : `approval by ${a.by} no longer holds (matched again since)`;
}

// --- scrubbing --------------------------------------------------------------------------
$("scrub").oninput = () => { app.i = +$("scrub").value; showFrame(); };
document.addEventListener("keydown", (ev) => {
  if (ev.target.tagName === "INPUT" && ev.target.type !== "range") return;
  if (ev.key === "ArrowRight" || ev.key === "ArrowLeft") {
    ev.preventDefault();
    app.i += ev.key === "ArrowRight" ? 1 : -1;
    showFrame();
  }
});

(async () => {
  try {
    app.S = await call("/api/state");
  } catch (e) { status(`cannot load: ${e.message}`, true); return; }
  app.steer = copy(app.S.steering);
  app.history = [{ steer: copy(app.S.steering), result: app.S.result }];
  $("title").textContent = app.S.remap.split("/").pop();
  $("scrub").max = app.S.target.frames.length - 1;
  makeWeights();
  showApproval(app.S.approval);
  showSteering();
  showFrame();
  document.body.dataset.ready = "1";
  status("ready");
})();
