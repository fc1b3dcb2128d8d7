// usdsprite annotate: click joints, mark occlusions, save, try the tracker. No dependencies.
"use strict";
const state = { info: null, index: 0, clicks: {}, init: null, keys: [], occluded: [], tracked: null,
                selected: 0, image: new Image() };
window.annotator = state;  // for tests and the console
// the token made when annotate started: it came in this page's address, every request sends it
const TOKEN = new URLSearchParams(window.location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const canvas = $("view"), ctx = canvas.getContext("2d");

function frame() { return state.info.frames[state.index]; }
function status(text) { $("status").textContent = text; }

function joints(frameNo) {  // what to draw: clicks, else a saved key, else the tracking
  if (state.clicks[frameNo]) return { pos: state.clicks[frameNo], kind: "click" };
  const key = (state.init && state.init.frame === frameNo) ? state.init
    : state.keys.find((k) => k.frame === frameNo);
  if (key) return { pos: state.info.joints.map((n) => key.joints[n] || null), kind: "key" };
  if (state.tracked) {
    const i = state.tracked.frames.indexOf(frameNo);
    if (i >= 0) return { pos: state.tracked.positions[i], kind: "tracked" };
  }
  return null;
}

function draw() {
  ctx.drawImage(state.image, 0, 0);
  const j = joints(frame());
  if (!j) return;
  ctx.lineWidth = 3;
  ctx.strokeStyle = j.kind === "tracked" ? "#fc3" : "#3f6";
  for (const [a, b] of state.info.limbs) {
    if (!j.pos[a] || !j.pos[b]) continue;
    ctx.beginPath(); ctx.moveTo(j.pos[a][0], j.pos[a][1]); ctx.lineTo(j.pos[b][0], j.pos[b][1]); ctx.stroke();
  }
  ctx.fillStyle = "#f36";
  j.pos.forEach((p) => { if (p) { ctx.beginPath(); ctx.arc(p[0], p[1], 4, 0, 7); ctx.fill(); } });
}

function show(index) {
  state.index = Math.max(0, Math.min(index, state.info.frames.length - 1));
  $("scrub").value = state.index;
  $("frameNo").textContent = frame();
  state.image.onload = draw;
  state.image.src = `/api/frame/${frame()}.jpg?token=${encodeURIComponent(TOKEN)}`;
  listJoints();
}

function listJoints() {
  const clicks = state.clicks[frame()] || [];
  $("joints").innerHTML = "";
  state.info.joints.forEach((name, i) => {
    const d = document.createElement("div");
    d.className = "joint" + (i === state.selected ? " sel" : "") + (clicks[i] ? " done" : "");
    d.textContent = name;
    d.dataset.joint = name;
    d.onclick = () => { state.selected = i; listJoints(); };
    $("joints").appendChild(d);
  });
}

function complete(frameNo) {  // the body's joints clicked (a foot or a hand may be left to the model)
  const c = state.clicks[frameNo];
  return c && state.info.joints.every((_, i) => c[i] || i >= state.info.required);
}

function asJoints(frameNo) {
  const c = state.clicks[frameNo], out = {};
  state.info.joints.forEach((n, i) => { if (c[i]) out[n] = [c[i][0], c[i][1]]; });
  return { frame: frameNo, joints: out };
}
const NEEDS = () => `click the body's ${state.info.required} joints on this frame first`;

function summary() {
  $("initInfo").textContent = state.init ? `frame ${state.init.frame}` : "none";
  $("keyInfo").textContent = state.keys.length ? state.keys.map((k) => k.frame).join(", ") : "none";
  $("occList").innerHTML = "";
  state.occluded.forEach((s, i) => {
    const li = document.createElement("li");
    li.textContent = s + " ";
    const x = document.createElement("button"); x.textContent = "x";
    x.onclick = () => { state.occluded.splice(i, 1); summary(); };
    li.appendChild(x); $("occList").appendChild(li);
  });
}

canvas.addEventListener("click", (ev) => {
  const r = canvas.getBoundingClientRect();
  const x = (ev.clientX - r.left) * canvas.width / r.width, y = (ev.clientY - r.top) * canvas.height / r.height;
  const c = state.clicks[frame()] || (state.clicks[frame()] = []);
  c[state.selected] = [Math.round(x * 100) / 100, Math.round(y * 100) / 100];
  state.selected = Math.min(state.selected + 1, state.info.joints.length - 1);
  draw(); listJoints();
});
$("scrub").addEventListener("input", (ev) => show(Number(ev.target.value)));
document.addEventListener("keydown", (ev) => {
  if (ev.key === "ArrowRight") show(state.index + 1);
  if (ev.key === "ArrowLeft") show(state.index - 1);
});
$("useFrame").onclick = () => {
  if (!complete(frame())) return status(NEEDS());
  state.init = asJoints(frame()); summary(); status(`start: frame ${frame()}`);
};
$("addKey").onclick = () => {
  if (!complete(frame())) return status(NEEDS());
  state.keys = state.keys.filter((k) => k.frame !== frame()).concat([asJoints(frame())]);
  summary(); status(`correction on frame ${frame()}`);
};
$("addOcc").onclick = () => {
  const a = Number($("occFrom").value), b = Number($("occTo").value), j = $("occJoint").value;
  if (!Number.isInteger(a) || !Number.isInteger(b) || b < a) return status("give FROM <= TO frames");
  state.occluded.push(j ? `${j}:${a}-${b}` : `${a}-${b}`); summary();
};
async function post(url, body) {
  const r = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json",
                                                          "X-Usdsprite-Token": TOKEN },
                              body: JSON.stringify(body) });
  const doc = await r.json();
  if (!r.ok) throw new Error(doc.error || r.statusText);
  return doc;
}
$("propose").onclick = async () => {
  try {
    status("finding the person...");
    const doc = await post("/api/propose", { frame: frame() });
    state.clicks[frame()] = doc.joints;  // the user corrects what is off, joint by joint
    state.selected = 0;
    draw(); listJoints();
    status(`proposed the joints on frame ${frame()}: click a joint in the list, then its place, to correct it`);
  } catch (e) { status(`error: ${e.message}`); }
};
$("save").onclick = async () => {
  try {
    const doc = await post("/api/annotations", { init: state.init, keys: state.keys, occluded: state.occluded });
    status(`saved ${doc.saved.length} files`);
  } catch (e) { status(`error: ${e.message}`); }
};
$("track").onclick = async () => {
  try {
    await $("save").onclick();
    status("tracking...");
    state.tracked = await post("/api/track", {});
    status(`tracked ${state.tracked.frames.length} frames, ${state.tracked.flagged.length} joints flagged`);
    draw();
  } catch (e) { status(`error: ${e.message}`); }
};

(async () => {
  const get = (url) => fetch(url, { headers: { "X-Usdsprite-Token": TOKEN } });
  state.info = await (await get("/api/info")).json();
  const saved = await (await get("/api/annotations")).json();
  state.init = saved.init; state.keys = saved.keys; state.occluded = saved.occluded;
  canvas.width = state.info.size[0]; canvas.height = state.info.size[1];
  $("scrub").max = state.info.frames.length - 1;
  state.info.joints.forEach((n) => { const o = document.createElement("option"); o.value = n; o.textContent = n; $("occJoint").appendChild(o); });
  summary(); show(0);
  document.body.dataset.ready = "1";
})();
