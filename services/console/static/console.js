// AME operator console: polls the console's JSON state, shows the camera and the top-down map,
// sends keyboard / gamepad input to the browser device backend. No libraries.
"use strict";

const $ = (id) => document.getElementById(id);
const STATE_PERIOD_MS = 100, MAP_PERIOD_MS = 250, INPUT_PERIOD_MS = 50;
const MODES = ["amgpf", "gpf", "lh"];
const KEYMAP = { ArrowUp: "up", KeyW: "up", ArrowDown: "down", KeyS: "down",
                 ArrowLeft: "left", KeyA: "left", ArrowRight: "right", KeyD: "right" };

const S = { state: null, linkOk: false, rttMs: null, keys: new Set(), focused: true,
            camSeq: -1, camUrl: null, camFrames: [], displayMs: null, mapUrl: null,
            padButtons: [], inputs: 0, lastInput: null };

// ------------------------------------------------------------------ helpers
const fmt = (v, d = 1, unit = "") => (v === null || v === undefined) ? "–" : v.toFixed(d) + unit;
function esc(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;",
                                                                 ">": "&gt;", '"': "&quot;" })[c]); }
function toLogin(r) {                 // off loopback, without the token: the login page
  if (r.status === 401) location.replace("/login");
  return r;
}
async function post(path, body) {
  const r = toLogin(await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" },
                                        body: JSON.stringify(body) }));
  return r.json();
}
function downReason(stream, service) {
  const svc = S.state && S.state.services[service];
  if (svc && svc.never_seen) return `${service} not running`;
  if (svc && !svc.alive) return `${service} is down`;
  if (!stream || stream.age_s === null) return "no data yet";
  return `no data for ${stream.age_s.toFixed(1)} s`;
}

// ------------------------------------------------------------------ state polling
async function pollState() {
  const t0 = performance.now();
  try {
    const r = toLogin(await fetch("/api/state", { cache: "no-store" }));
    if (!r.ok) throw new Error(r.status);
    S.state = await r.json();
    S.rttMs = performance.now() - t0;
    S.linkOk = true;
    render(S.state);
  } catch (e) {
    S.linkOk = false;
    renderLinkDown();
  } finally {
    setTimeout(pollState, STATE_PERIOD_MS);
  }
}

function renderLinkDown() {
  const link = $("link");
  link.textContent = "console: not reachable";
  link.className = "chip down";
  $("camera").classList.add("stale");
  $("camera-down").classList.remove("hidden");
  $("camera-down").textContent = "console server not reachable";
}

function render(st) {
  $("robot").textContent = "robot " + st.robot;
  const link = $("link");
  link.textContent = `console: ${fmt(S.rttMs, 0, " ms")} round trip`;
  link.className = "chip ok";
  renderServices(st.services);
  renderCameraStatus(st);
  renderMapStatus(st);
  renderHaptics(st);
  renderDrive(st);
  renderTrial(st.trial);
  renderStreams(st.streams);
  rumble(st.force);
  if (window.renderSession) window.renderSession(st.session);
}

function renderServices(services) {
  const names = Object.keys(services).sort();
  $("services").innerHTML = names.map((n) => {
    const s = services[n];
    const cls = s.alive ? "ok" : (s.never_seen ? "never" : "down");
    const label = s.alive ? "up" : (s.never_seen ? "not seen" : "DOWN");
    return `<span class="chip ${cls}" data-service="${esc(n)}">${esc(n)}: ${label}</span>`;
  }).join("");
}

function renderCameraStatus(st) {
  const cam = st.streams.camera, img = $("camera"), down = $("camera-down");
  if (cam.ok) {
    img.classList.remove("stale");
    down.classList.add("hidden");
  } else {
    img.classList.add("stale");       // down is shown as down, never as a frozen frame
    down.classList.remove("hidden");
    down.textContent = "camera: " + downReason(cam, "sim");
  }
  const sal = st.streams.saliency;
  const now = performance.now();
  S.camFrames = S.camFrames.filter((t) => now - t < 2000);
  $("camera-info").innerHTML =
    `seq ${cam.seq ?? "–"} · ${fmt(cam.rate_hz, 1, " Hz")} received · ` +
    `${fmt(S.camFrames.length / 2, 1, " Hz")} shown · frame→screen ${fmt(S.displayMs, 0, " ms")}` +
    (cam.source_latency_ms !== null ? ` · source→console ${fmt(cam.source_latency_ms, 0, " ms")}` : "") +
    `<br>saliency ${sal.ok ? (st.saliency ? esc(st.saliency.source) : "") + " " +
      fmt(sal.rate_hz, 1, " Hz") + " · camera→saliency " + fmt(sal.after_camera_ms, 0, " ms")
      : '<span class="bad">' + downReason(sal, "saliency") + "</span>"}`;
}

function renderMapStatus(st) {
  const s = st.streams, parts = [];
  for (const [name, svc] of [["occupancy", "mapper"], ["attentiveness", "memory"], ["odom", "sim"]]) {
    parts.push(s[name].ok ? `${name} ${fmt(s[name].rate_hz, 1, " Hz")}`
      : `<span class="bad">${name}: ${esc(downReason(s[name], svc))}</span>`);
  }
  const o = st.odom, a = st.attentiveness;
  if (a && s.attentiveness.ok) parts.push(`attended max ${fmt(a.max, 2)}, ${a.cells_above_half} cells > 0.5`);
  const pose = o && (s.odom.ok ? "" : '<span class="bad">last known pose: </span>') +
    `x ${fmt(o.x, 2)} m, y ${fmt(o.y, 2)} m, heading ${fmt(o.yaw * 180 / Math.PI, 0, "°")}` +
    (s.odom.ok ? `, v ${fmt(o.v, 2, " m/s")}, ω ${fmt(o.w, 2, " rad/s")}` : "");
  $("map-info").innerHTML = parts.join(" · ") + (o ? "<br>" + pose : "") +
    `<br><span class="dim">grey unknown · white free · black occupied · orange attentiveness ·` +
    ` blue robot · red force · boxes working areas</span>`;
  const down = $("map-down");
  const allDown = !s.occupancy.ok && !s.attentiveness.ok && !s.odom.ok;
  down.classList.toggle("hidden", !allDown);
  $("map").classList.toggle("stale", allDown);
  down.textContent = allDown ? "map: " + downReason(s.occupancy, "mapper") : "";
}

function renderHaptics(st) {
  const f = st.force, ok = st.streams.force.ok;
  const active = ok && f ? f.mode : null;
  $("mode").innerHTML = active ? active.toUpperCase()
    : `<span class="bad">${esc(downReason(st.streams.force, "haptics"))}</span>`;
  document.querySelectorAll("#mode-buttons button").forEach((b) => {
    b.classList.toggle("active", b.dataset.mode === (active || st.mode.commanded));
  });
  $("force-info").innerHTML = f && ok
    ? `|F| ${fmt(f.magnitude_n, 2, " N")} · fx ${fmt(f.force[0], 2)} fy ${fmt(f.force[1], 2)} · ` +
      `status ${esc(f.status)} · ${fmt(st.streams.force.rate_hz, 0, " Hz")}`
    : "no force";
  drawForce(f && ok ? f.force : null, st.drive);
}

function drawForce(force, drive) {
  const c = $("force"), g = c.getContext("2d"), r = c.width / 2;
  g.clearRect(0, 0, c.width, c.height);
  g.strokeStyle = "#444"; g.lineWidth = 1;
  for (const k of [0.33, 0.66, 1]) { g.beginPath(); g.arc(r, r, (r - 4) * k, 0, 2 * Math.PI); g.stroke(); }
  g.fillStyle = "#2f81f7"; g.beginPath(); g.moveTo(r, r - 12); g.lineTo(r - 8, r + 8);
  g.lineTo(r + 8, r + 8); g.closePath(); g.fill();     // the robot, facing up (forward)
  if (drive && drive.position) {                        // the virtual handle
    const lim = Math.max(Math.abs(drive.position[0]), Math.abs(drive.position[1]), 1e-9);
    const p = drive.position, s = (r - 6) / Math.max(lim, 0.05);
    g.fillStyle = "#d29922"; g.beginPath();
    g.arc(r - p[1] * s, r - p[0] * s, 5, 0, 2 * Math.PI); g.fill();
  }
  if (!force) return;
  const maxN = 10, [fx, fy] = force;
  const len = Math.min(1, Math.hypot(fx, fy) / maxN) * (r - 6);
  if (len < 1) return;
  const ang = Math.atan2(-fy, fx);                      // robot frame: x up on screen, y left
  const tx = r + len * Math.sin(ang), ty = r - len * Math.cos(ang);
  g.strokeStyle = "#f85149"; g.lineWidth = 4; g.beginPath(); g.moveTo(r, r); g.lineTo(tx, ty); g.stroke();
  g.beginPath(); g.arc(tx, ty, 5, 0, 2 * Math.PI); g.fillStyle = "#f85149"; g.fill();
}

function renderDrive(st) {
  const d = st.drive, cmd = st.cmd_vel;
  const cmdTxt = cmd && st.streams.cmd_vel.ok
    ? `cmd_vel ${fmt(cmd.linear, 2, " m/s")} / ${fmt(cmd.angular, 2, " rad/s")}`
    : `<span class="bad">cmd_vel: ${downReason(st.streams.cmd_vel, "device")}</span>`;
  if (!d.enabled) {
    $("drive-info").innerHTML = `driving from this page is off (start with <code>--drive</code>)` +
      `<br>${cmdTxt}` + (st.device ? ` · device ${esc(st.device.backend)}` : "");
    return;
  }
  const safety = d.safety === "ok" ? '<span style="color:var(--ok)">enabled</span>'
    : `<span class="warn">zeroed: ${esc(d.safety)}</span>`;
  $("drive-info").innerHTML = `browser backend ${safety} · input ${esc(d.source)}` +
    ` (${fmt(d.input_age_s === null ? null : d.input_age_s * 1000, 0, " ms")} ago)<br>${cmdTxt}` +
    (d.conflict ? '<br><span class="bad">a device service is also running: both publish cmd_vel</span>' : "") +
    (S.pad ? `<br>gamepad: ${esc(S.pad.id)}${S.pad.vibrationActuator ? " (rumble)" : ""}` : "");
}

function renderTrial(t) {
  const p = t.progress;
  const outcome = t.outcome ? ` · <b>${esc(t.outcome)}</b>` : "";
  $("trial-info").innerHTML = (p ? `${p.running ? "running" : "not running"} · ` +
    `${fmt(p.elapsed_s, 1, " s")} · distance ${fmt(p.distance_m, 1, " m")} · ` : "") +
    `collisions <b id="collisions">${t.collisions}</b>` + outcome +
    (t.env ? ` · env ${esc(t.env.env)}` : "");
  const areas = (t.env && t.env.working_areas) || [];
  $("areas").innerHTML = areas.map((a, i) => {
    const s = (p && p.areas && p.areas[i]) || {};
    const need = s.required_s ?? a.dwell_s ?? 1;
    const frac = s.done ? 1 : Math.min(1, (s.dwell_s || 0) / need);
    return `<div class="area ${s.done ? "done" : ""}">${esc(a.name)}: ` +
      `${s.done ? "done" : s.inside ? `dwell ${fmt(s.dwell_s, 1)} / ${fmt(need, 1)} s` : "not reached"}` +
      `<div class="bar"><div style="width:${(100 * frac).toFixed(0)}%"></div></div></div>`;
  }).join("");
  $("events").innerHTML = t.events.map((e) =>
    `<li>${fmt(e.stamp, 1, " s")} ${esc(e.kind)} ${esc(JSON.stringify(e.data)).slice(0, 90)}</li>`).join("");
}

function renderStreams(streams) {
  $("streams").querySelector("tbody").innerHTML = Object.entries(streams).map(([n, s]) => {
    const lat = n === "saliency" ? s.after_camera_ms : s.source_latency_ms;
    return `<tr data-stream="${esc(n)}"><td>${esc(n)}</td>` +
      `<td class="${s.ok ? "ok" : "down"}">${s.ok ? "ok" : (s.age_s === null ? "no data" : "DOWN")}</td>` +
      `<td>${fmt(s.rate_hz, 1, " Hz")}</td><td>${fmt(s.age_s === null ? null : s.age_s * 1000, 0, " ms")}</td>` +
      `<td>${fmt(lat, 1, " ms")}</td><td>${s.seq ?? "–"}</td></tr>`;
  }).join("");
}

// ------------------------------------------------------------------ images
async function pollCamera() {       // long polling: the server answers when a new frame is in
  let delay = 0;
  try {
    const t0 = performance.now();
    const r = await fetch(`/camera.jpg?overlay=${$("overlay").checked ? 1 : 0}&after=${S.camSeq}`,
                          { cache: "no-store" });
    if (r.status === 200) {
      {
        const seq = parseInt(r.headers.get("X-Frame-Seq"), 10);
        const age = parseFloat(r.headers.get("X-Frame-Age-Ms"));
        const waited = parseFloat(r.headers.get("X-Wait-Ms")) || 0;
        const url = URL.createObjectURL(await r.blob());
        const img = $("camera");
        await new Promise((ok) => { img.onload = ok; img.onerror = ok; img.src = url; });
        if (S.camUrl) URL.revokeObjectURL(S.camUrl);
        S.camUrl = url; S.camSeq = seq;
        img.dataset.seq = String(seq);
        S.displayMs = age + (performance.now() - t0 - waited);
        S.camFrames.push(performance.now());
      }
    } else if (r.status !== 204) {
      delay = 500;                      // no frame yet
    }
  } catch (e) { delay = 1000; /* the state poll reports the link */ }
  setTimeout(pollCamera, delay);
}

async function pollMap() {
  try {
    const r = await fetch("/map.png", { cache: "no-store" });
    if (r.ok) {
      const url = URL.createObjectURL(await r.blob());
      const img = $("map");
      await new Promise((ok) => { img.onload = ok; img.onerror = ok; img.src = url; });
      if (S.mapUrl) URL.revokeObjectURL(S.mapUrl);
      S.mapUrl = url;
    }
  } catch (e) { /* the state poll reports the link */ }
  setTimeout(pollMap, MAP_PERIOD_MS);
}

// ------------------------------------------------------------------ input
function gamepad() {
  const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter(Boolean) : [];
  return pads.length ? pads[0] : null;
}

function padButtons(pad) {
  const pressed = pad.buttons.map((b) => b.pressed);
  const edge = (i) => pressed[i] && !S.padButtons[i];
  if (edge(3)) {                                  // Y: next haptic mode
    const cur = (S.state && S.state.mode && (S.state.mode.active || S.state.mode.commanded)) || "amgpf";
    setMode(MODES[(MODES.indexOf(cur) + 1) % MODES.length]);
  }
  if (edge(9)) simCommand("reset");               // Start: reset the trial
  if (edge(8)) $("overlay").checked = !$("overlay").checked;   // Back: saliency overlay
  S.padButtons = pressed;
  return pressed;
}

function axes() {
  const k = S.keys, defl = (S.state && S.state.drive.keyboard_deflection) || 0.6;
  let x = ((k.has("up") ? 1 : 0) - (k.has("down") ? 1 : 0)) * defl;
  let y = ((k.has("left") ? 1 : 0) - (k.has("right") ? 1 : 0)) * defl;
  let source = k.size ? "keyboard" : "none";
  const pad = S.pad;
  if (pad) {
    const b = pad.buttons.map((btn) => btn.pressed);
    const px = -(pad.axes[1] || 0) + (b[12] ? 1 : 0) - (b[13] ? 1 : 0);   // stick up / d-pad
    const py = -(pad.axes[0] || 0) + (b[14] ? 1 : 0) - (b[15] ? 1 : 0);
    if (Math.abs(px) > 0.02 || Math.abs(py) > 0.02 || !k.size) {
      if (Math.abs(px) > 0.02 || Math.abs(py) > 0.02) source = "gamepad";
      x = Math.max(-1, Math.min(1, x + px)); y = Math.max(-1, Math.min(1, y + py));
    }
  }
  return { x, y, source };
}

async function sendInput() {
  try {
    const st = S.state;
    S.pad = gamepad();
    if (S.pad) padButtons(S.pad);       // mode / reset buttons work without driving too
    if (st && st.drive.enabled && S.focused && document.visibilityState === "visible") {
      const a = axes();
      S.lastInput = a;
      await post("/api/input", a);
      S.inputs += 1;
    }
  } catch (e) { /* the backend zeroes cmd_vel when input stops */ }
  setTimeout(sendInput, INPUT_PERIOD_MS);
}

function release() {
  S.keys.clear();
  if (S.state && S.state.drive.enabled) post("/api/input", { release: true }).catch(() => {});
}

function rumble(force) {
  const pad = S.pad;
  if (!pad || !pad.vibrationActuator || !force || !force.rumble) return;
  const m = force.rumble;                         // |F| / device max force, 0..1
  if (m < 0.02) return;
  pad.vibrationActuator.playEffect("dual-rumble", { duration: STATE_PERIOD_MS + 50,
    strongMagnitude: m, weakMagnitude: m }).catch(() => {});
}

function setMode(mode) { post("/api/mode", { mode }).catch(() => {}); }
function simCommand(command) { post("/api/sim", { command }).catch(() => {}); }

window.addEventListener("keydown", (e) => {
  const k = KEYMAP[e.code] || KEYMAP[e.key];
  S.focused = true;
  if (!k || (e.target.closest && e.target.closest("#session"))) return;  // the TLX's own keys
  S.keys.add(k);
  e.preventDefault();
});
window.addEventListener("keyup", (e) => {
  const k = KEYMAP[e.code] || KEYMAP[e.key];
  if (!k) return;
  S.keys.delete(k);
  e.preventDefault();
});
window.addEventListener("blur", () => { S.focused = false; release(); });
window.addEventListener("focus", () => { S.focused = true; });
document.addEventListener("visibilitychange", () => {
  if (document.visibilityState !== "visible") release();
});
window.addEventListener("pagehide", release);
document.querySelectorAll("#mode-buttons button").forEach((b) =>
  b.addEventListener("click", () => setMode(b.dataset.mode)));
$("reset").addEventListener("click", () => simCommand("reset"));
$("start").addEventListener("click", () => simCommand("start"));
$("stop").addEventListener("click", () => simCommand("stop"));
$("overlay").addEventListener("change", () => { S.camSeq = -1; });

pollState(); pollCamera(); pollMap(); sendInput();
