// hatlink web view: draws the LiveState the server pushes over /ws
// (hatlink/live/web.py; fields as in hatlink/live/state.py). Plain JS, no build step.
"use strict";

const NO_UPDATE_S = 1.0;      // no state from the server for this long: stale
const OLD_FRAME_S = 0.5;      // the newest hat frame older than this: stale
const CAMERA_STALE_S = 1.0;   // no camera image for this long: the pane is stale
const BACKOFF_S = [0.25, 0.5, 1, 2, 3];  // reconnect delays, then 3 s each

const STATE_TEXT = {
  idle: "■ idle", calibrating: "◔ calibrating", active: "▶ active", switching: "⇄ switching",
  stopped: "■ stopped", stale: "⚠ stale", fault: "✖ fault",
};
const NAMES = {
  base_translate: "drive", base_rotate: "turn", lift: "lift", arm: "arm",
  wrist_yaw: "wrist yaw", wrist_pitch: "wrist pitch", gripper: "gripper",
};

const $ = (id) => document.getElementById(id);
const view = {
  state: null, lastStateAt: -Infinity, connected: false, attempt: 0, retryAt: 0,
  camera: null, images: 0, lastImageAt: -Infinity, imageUrl: null,
};

function fmtDeg(v) {
  if (v === null || v === undefined) return "—";
  const r = Math.round(v);
  return (r > 0 ? "+" : r < 0 ? "−" : "") + Math.abs(r) + "°";
}

function setRect(el, x0, x1, y0, y1) {
  el.setAttribute("x", x0); el.setAttribute("y", y0);
  el.setAttribute("width", Math.max(0, x1 - x0)); el.setAttribute("height", Math.max(0, y1 - y0));
}

function setLabel(id, text, now) {
  const el = $(id);
  el.classList.toggle("none", text === null);
  el.classList.toggle("now", now);
  el.querySelector(".what").textContent = (now ? "➜ " : "") + (text === null ? "(nothing)" : text);
}

// The diagram: x = roll (tilt right → right), y = −pitch (head forward → up,
// like a joystick pushed forward). The dot is the head's tilt from its zero.
function drawDiagram(st) {
  const p = st.pitch, r = st.roll;
  const R = Math.ceil(Math.max(p.sat_pos, p.sat_neg, r.sat_pos, r.sat_neg) + 12);
  const svg = $("diagram");
  svg.setAttribute("viewBox", `${-R} ${-R} ${2 * R} ${2 * R}`);
  setRect($("full"), -R, R, -R, R);
  setRect($("sat"), -r.sat_neg, r.sat_pos, -p.sat_pos, p.sat_neg);
  setRect($("dead"), -r.dead_neg, r.dead_pos, -p.dead_pos, p.dead_neg);
  const c = $("comfort");
  const hasComfort = r.comfort_pos !== null && r.comfort_neg !== null && p.comfort_pos !== null && p.comfort_neg !== null;
  c.toggleAttribute("hidden", !hasComfort);  // an SVG element has no .hidden property
  if (hasComfort) setRect(c, -r.comfort_neg, r.comfort_pos, -p.comfort_pos, p.comfort_neg);
  for (const a of svg.querySelectorAll(".axis")) {
    if (a.getAttribute("y1") === "0") { a.setAttribute("x1", -R); a.setAttribute("x2", R); }
    else { a.setAttribute("y1", -R); a.setAttribute("y2", R); }
  }
  $("dead-text").setAttribute("y", Math.min(p.dead_neg - 2, 12));
  $("sat-text").setAttribute("y", -p.sat_pos - 2);
  const dot = $("dot");
  const have = p.deviation_deg !== null && r.deviation_deg !== null;
  dot.toggleAttribute("hidden", !have);
  if (have) {
    const lim = R - 5;
    const x = Math.max(-lim, Math.min(lim, r.deviation_deg));
    const y = Math.max(-lim, Math.min(lim, -p.deviation_deg));
    dot.setAttribute("cx", x.toFixed(2)); dot.setAttribute("cy", y.toFixed(2));
  }
  // only an active Teleop drives: a tilt while stale, switching, idle... moves nothing (as in the terminal view)
  const driving = st.state === "active";
  setLabel("label-pitch-pos", p.label_pos, driving && p.drive > 0);
  setLabel("label-pitch-neg", p.label_neg, driving && p.drive < 0);
  setLabel("label-roll-pos", r.label_pos, driving && r.drive > 0);
  setLabel("label-roll-neg", r.label_neg, driving && r.drive < 0);
  $("readout").textContent = have
    ? `pitch ${fmtDeg(p.deviation_deg)} · roll ${fmtDeg(r.deviation_deg)}` + (st.calibrated ? "" : " (not calibrated)")
    : "no head data yet";
}

function drawSpeeds(st) {
  const wanted = new Set([st.pitch.actuator, st.roll.actuator]);
  const box = $("speeds");
  box.textContent = "";
  for (const a of st.actuators) {
    if (!wanted.has(a.name) && a.velocity === 0) continue;
    const name = document.createElement("div");
    name.className = "speed-name"; name.textContent = NAMES[a.name] || a.name;
    const bar = document.createElement("div");
    bar.className = "bar"; bar.dataset.actuator = a.name;
    const f = Math.max(-1, Math.min(1, a.fraction));
    const fill = document.createElement("div");
    fill.className = "fill";
    fill.style.left = (f >= 0 ? 50 : 50 + 50 * f) + "%";
    fill.style.width = (50 * Math.abs(f)) + "%";
    const mid = document.createElement("div"); mid.className = "mid";
    const txt = document.createElement("div"); txt.className = "txt";
    txt.textContent = a.velocity === 0 ? "still"
      : `${a.label} ${Math.round(100 * Math.abs(f))} % (${a.velocity.toFixed(3)} ${a.unit})`;
    bar.append(fill, mid, txt);
    box.append(name, bar);
  }
}

function drawHealth(st) {
  const l = st.link, g = st.gate;
  const parts = [];
  parts.push(`link ${l.state || "fed by hand"}`);
  parts.push(l.last_frame_age_s === null ? "no frame yet" : `last frame ${l.last_frame_age_s.toFixed(2)} s ago`);
  parts.push(`${l.frames_lost} lost`, `${l.reconnects} reconnects`);
  parts.push(l.battery_mv ? `battery ${l.battery_mv} mV` + (l.low_battery ? " LOW" : "") : "battery —");
  if (l.calib) parts.push(`IMU calib ${l.calib.join("/")}`);
  if (l.sensor_fault) parts.push("SENSOR FAULT");
  parts.push(`gate: ${g.interventions} interventions` + (g.holding ? ` (holding: ${g.holding})` : ""));
  parts.push(`robot ${st.robot}` + (st.moves_robot ? "" : " (moves nothing)"));
  $("health").textContent = parts.join(" · ");
}

function dataStale(st, now) {
  if (!view.connected) return "the server is gone";
  if (now - view.lastStateAt > NO_UPDATE_S) return `no update from hatlink for ${(now - view.lastStateAt).toFixed(1)} s`;
  if (!st) return "waiting for the first update";
  if (st.link.state === "lost") return "the hat's link is lost";
  if (st.link.last_frame_age_s === null) return "no data from the hat yet";
  if (st.state === "stale" || st.link.last_frame_age_s > OLD_FRAME_S)
    return `no fresh data from the hat for ${st.link.last_frame_age_s.toFixed(1)} s`;
  return null;
}

function drawStale(now) {
  const why = dataStale(view.state, now);
  document.body.dataset.stale = why ? "1" : "0";
  // no update from the server (or none at all): the mode, state and speeds shown are only the last known
  const quiet = now - view.lastStateAt;
  const old = view.state !== null && (!view.connected || quiet > NO_UPDATE_S);
  document.body.dataset.old = old ? "1" : "0";
  const ago = isFinite(quiet) ? ` ${quiet.toFixed(1)} s ago` : "";
  $("mode-caption").textContent = old ? `MODE (last known,${ago})` : "MODE";
  $("state-caption").textContent = old ? `STATE (last known,${ago})` : "STATE";
  $("speeds-caption").textContent = old
    ? `LAST KNOWN SPEEDS (${ago.trim()}): what the robot does now is not known here`
    : "COMMANDED SPEEDS (what the robot was given, after the safety gate)";
  const el = $("stale");
  el.hidden = !why || !view.connected;
  if (why) el.textContent = "⚠ STALE: " + why;
}

function draw(st) {
  $("mode").textContent = st.mode;
  const s = $("state");
  s.dataset.state = st.state;
  s.textContent = STATE_TEXT[st.state] || st.state;
  const pr = $("prompt");
  pr.hidden = !st.switch_prompt;
  pr.textContent = st.switch_prompt ? "→ " + st.switch_prompt : "";
  drawDiagram(st);
  drawSpeeds(st);
  drawHealth(st);
}

function drawCamera(now) {
  const pane = $("camera-pane");
  pane.hidden = view.camera === null;
  if (view.camera === null) return;
  const age = (now - view.lastImageAt);
  const stale = age > CAMERA_STALE_S;
  $("camera-frame").classList.toggle("stale", stale);
  $("camera-stale").hidden = !stale;
  $("camera-stale").textContent = view.images === 0 ? "CAMERA: NO IMAGE YET"
    : `CAMERA STALE: no image for ${age.toFixed(1)} s`;
  $("camera-status").textContent = `camera: ${view.images} image${view.images === 1 ? "" : "s"}` + (stale ? " (stale)" : " (live)");
  $("camera-status").title = view.camera.source;
  document.body.dataset.cameraStale = stale ? "1" : "0";
  const img = $("camera-img");
  const deg = view.camera.rotate_deg || 0;
  const frame = $("camera-frame");
  frame.classList.toggle("quarter", deg === 90 || deg === 270);
  img.style.transform = deg ? `rotate(${deg}deg)` : "";
  if (deg === 90 || deg === 270) {
    // turned a quarter: lay the image out in the frame's height by its width, so it fits once turned
    img.style.width = frame.clientHeight + "px";
    img.style.height = frame.clientWidth + "px";
  } else {
    img.style.width = img.style.height = "";
  }
}

function drawConn(now) {
  const c = $("conn");
  if (view.connected) {
    document.body.dataset.conn = "live";
    c.textContent = "● connected to hatlink";
  } else if (view.attempt > 0) {
    document.body.dataset.conn = "gone";
    const wait = Math.max(0, view.retryAt - now);
    c.textContent = `⚠ SERVER GONE: reconnecting in ${wait.toFixed(1)} s (attempt ${view.attempt})`;
  } else {
    document.body.dataset.conn = "connecting";
    c.textContent = "… connecting to hatlink";
  }
}

function onImage(data) {
  const blob = new Blob([data]);
  const url = URL.createObjectURL(blob);
  const img = $("camera-img");
  const old = view.imageUrl;
  img.onload = () => { if (old) URL.revokeObjectURL(old); };
  img.src = url;
  view.imageUrl = url;
  view.images += 1;
  view.lastImageAt = performance.now() / 1000;
  img.dataset.count = String(view.images);
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  ws.onmessage = (ev) => {
    const now = performance.now() / 1000;
    if (typeof ev.data !== "string") { onImage(ev.data); return; }
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") {
      view.connected = true; view.attempt = 0;
      view.camera = msg.camera;
    } else if (msg.type === "state") {
      view.state = msg.state; view.lastStateAt = now;
      draw(msg.state);
    }
    tick();
  };
  ws.onclose = () => {
    view.connected = false;
    const delay = BACKOFF_S[Math.min(view.attempt, BACKOFF_S.length - 1)] * (0.8 + 0.4 * Math.random());
    view.attempt += 1;
    view.retryAt = performance.now() / 1000 + delay;
    setTimeout(connect, delay * 1000);
    tick();
  };
}

function tick() {
  const now = performance.now() / 1000;
  drawConn(now);
  drawStale(now);
  drawCamera(now);
}

setInterval(tick, 200);
connect();
tick();
