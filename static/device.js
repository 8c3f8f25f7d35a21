// The gamepad / 3D-mouse page of one master: reads the Gamepad API (or a 3D mouse through
// WebHID), integrates the sticks as the master's velocity, and streams samples to the
// master's device socket (/api/sessions/{id}/masters/{name}/device); every control period's
// reply brings the force of eq. (7), the follow state and the tool tip back. Plain JS, no build.
"use strict";

const SEND_HZ = 100;          // samples a second while an input moves
const DEADZONE = 0.12;        // stick values below this are rest
const IDLE_MS = 250;          // after this long without input, the page stops sending
const RUMBLE_N = 5.0;         // N of force for full rumble
const HID_FULL = 350.0;       // a 3D mouse axis at full deflection (3Dconnexion reports)

const meta = (name) => document.querySelector(`meta[name="${name}"]`).content;
const $ = (id) => document.getElementById(id);
const session = meta("vfi-session"), master = meta("vfi-master");
const token = new URLSearchParams(location.search).get("token") || "";

const state = {
  ws: null, hello: null, last: null, pose: null, jaw: 0.0, clutch: false,
  lastInput: -1e9, sent: 0, hid: [0, 0, 0, 0, 0, 0], hidButtons: 0, rumbleAt: 0,
};

function socketUrl() {
  const u = new URL(`api/sessions/${encodeURIComponent(session)}/masters/${encodeURIComponent(master)}/device`,
                    document.baseURI);
  u.protocol = u.protocol === "https:" ? "wss:" : "ws:";
  u.searchParams.set("token", token);
  return u.toString();
}

function connect() {
  const ws = new WebSocket(socketUrl());
  state.ws = ws;
  ws.onopen = () => { $("connection").textContent = "connected"; };
  ws.onclose = (ev) => {
    $("connection").textContent = `closed (${ev.code}${ev.reason ? ": " + ev.reason : ""}); reconnecting...`;
    state.hello = null;
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "hello") {
      state.hello = m;
      state.pose = { p: m.position.slice(), q: m.wxyz.slice() };
      state.jaw = m.jaw ? Math.max(m.jaw.min, Math.min(m.jaw.max, 0.0)) : 0.0;
    } else if (m.type === "period") {
      state.last = m;
      if (m.t !== null && m.t !== state.lastT) {  // the first reply that echoes a sample: its round trip
        state.lastT = m.t;
        state.rtt = performance.now() - 1000 * m.t;
      }
    } else if (m.type === "error") {
      $("error").textContent = `${m.error}${m.allowed ? " (allowed: " + m.allowed + ")" : ""}`;
    }
  };
}

// ---------------------------------------------------------------- quaternions (w, x, y, z)
function qmul(a, b) {
  return [a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
          a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
          a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]];
}

function turn(q, w, dt) {  // q turned by the angular velocity w (rad/s, master axes) for dt
  const n = Math.hypot(w[0], w[1], w[2]);
  if (n * dt < 1e-9) return q;
  const h = 0.5 * n * dt, s = Math.sin(h) / n;
  const r = qmul([Math.cos(h), w[0] * s, w[1] * s, w[2] * s], q);
  const k = Math.hypot(...r);
  return r.map((x) => x / k);
}

// ---------------------------------------------------------------- input
const dz = (x) => (Math.abs(x) < DEADZONE ? 0.0 : (x - Math.sign(x) * DEADZONE) / (1.0 - DEADZONE));

function readInput() {
  // (velocity in [-1, 1]^3, angular velocity in [-1, 1]^3, clutch, jaw opening in [0, 1] or null, label)
  const pads = (navigator.getGamepads ? Array.from(navigator.getGamepads()) : []).filter((p) => p && p.connected);
  const camera = state.hello && state.hello.registration === "camera";
  for (const pad of pads) {
    const a = pad.axes, b = pad.buttons;
    const pressed = (i) => !!(b[i] && (b[i].pressed || b[i].value > 0.5));
    if (pad.mapping === "standard") {  // a gamepad: left stick x/y, right stick y up/down, right x turns
      const v = [dz(a[0] || 0), camera ? dz(a[1] || 0) : -dz(a[1] || 0), -dz(a[3] || 0)];
      return { v, w: [0, 0, -dz(a[2] || 0)], clutch: pressed(0), jaw: b[7] ? b[7].value : null, pad, label: pad.id };
    }
    if (a.length >= 6) {  // a 3D mouse seen as a gamepad: 3 translation and 3 rotation axes
      return { v: [dz(a[0]), dz(a[1]), dz(a[2])], w: [dz(a[3]), dz(a[4]), dz(a[5])], clutch: pressed(0),
               jaw: pressed(1) ? 1.0 : 0.0, pad, label: pad.id };
    }
  }
  if (state.hidDevice) {
    const h = state.hid.map((x) => dz(Math.max(-1, Math.min(1, x / HID_FULL))));
    return { v: h.slice(0, 3), w: h.slice(3, 6), clutch: !!(state.hidButtons & 1),
             jaw: state.hidButtons & 2 ? 1.0 : 0.0, pad: null, label: state.hidDevice.productName + " (WebHID)" };
  }
  return null;
}

// ---------------------------------------------------------------- the loop
function tick() {
  const dt = 1.0 / SEND_HZ, now = performance.now();
  const inp = readInput();
  $("input").textContent = inp ? inp.label : "no gamepad yet: press a button on it";
  if (!inp || !state.hello || !state.ws || state.ws.readyState !== WebSocket.OPEN) return;
  const moving = inp.v.some((x) => x !== 0) || inp.w.some((x) => x !== 0);
  const closed = state.hello.jaw ? Math.max(0, state.hello.jaw.min) : 0;  // a released trigger: the jaw closed
  const jaw = inp.jaw === null || !state.hello.jaw ? null
    : closed + Math.max(0, Math.min(1, inp.jaw)) * (state.hello.jaw.max - closed);
  const changed = inp.clutch !== state.clutch || (jaw !== null && Math.abs(jaw - state.jaw) > 1e-3);
  if (moving || changed) {
    if (now - state.lastInput > IDLE_MS && state.last) {  // resume from where the master is now
      state.pose = { p: state.last.master.position.slice(), q: state.last.master.wxyz.slice() };
    }
    state.lastInput = now;
  }
  if (now - state.lastInput > IDLE_MS) return;
  const speed = parseFloat($("speed").value) || 0.1, rate = parseFloat($("turn").value) || 1.0;
  state.pose.p = state.pose.p.map((x, i) => x + inp.v[i] * speed * dt);
  state.pose.q = turn(state.pose.q, inp.w.map((x) => x * rate), dt);
  state.clutch = inp.clutch;
  const msg = { position: state.pose.p, wxyz: state.pose.q, clutch: inp.clutch, t: now / 1000.0 };
  if (jaw !== null) { state.jaw = jaw; msg.jaw = jaw; }
  state.ws.send(JSON.stringify(msg));
  state.sent += 1;
  rumble(inp.pad, now);
}

function rumble(pad, now) {
  const act = pad && pad.vibrationActuator;
  if (!act || !state.last || now - state.rumbleAt < 50) return;
  state.rumbleAt = now;
  const f = Math.hypot(...state.last.force), m = Math.min(1.0, f / RUMBLE_N);
  if (m > 0.02) act.playEffect("dual-rumble", { duration: 60, strongMagnitude: m, weakMagnitude: m }).catch(() => {});
}

function show() {
  const m = state.last;
  if (m) {
    const f = Math.hypot(...m.force);
    $("state").textContent = m.state;
    $("force").textContent = `${f.toFixed(2)} N`;
    $("forcebar").style.width = `${Math.min(100, (100 * f) / 10.0)}%`;
    $("tip").textContent = m.tip.position.map((x) => (1000 * x).toFixed(1)).join(", ") + " mm";
    $("jaw").textContent = m.jaw === null ? "none" : `${m.jaw.toFixed(3)} rad`;
    $("active").textContent = m.active.length ? m.active.join(", ") : "none binding";
    if (state.rtt !== undefined) $("rtt").textContent = `${state.rtt.toFixed(1)} ms`;
  }
  $("samples").textContent = String(state.sent);
  requestAnimationFrame(show);
}

// ---------------------------------------------------------------- operator presence, WebHID
async function presence(present) {
  const r = await fetch(`api/sessions/${encodeURIComponent(session)}/operator`, {
    method: "PUT", headers: { "Content-Type": "application/json", "X-Operator-Token": token },
    body: JSON.stringify({ present }),
  });
  const body = await r.json();
  $("error").textContent = r.ok ? "" : body.error;
}

async function connectHid() {
  const [dev] = await navigator.hid.requestDevice({ filters: [{ vendorId: 0x256f }, { vendorId: 0x046d }] });
  if (!dev) return;
  await dev.open();
  state.hidDevice = dev;
  dev.addEventListener("inputreport", (e) => {  // report 1: translation (+ rotation on newer models), 2: rotation, 3: buttons
    const d = e.data, n = Math.floor(d.byteLength / 2), v = [];
    for (let i = 0; i < n; i++) v.push(d.getInt16(2 * i, true));
    if (e.reportId === 1) { state.hid.splice(0, v.length >= 6 ? 6 : 3, ...v.slice(0, v.length >= 6 ? 6 : 3)); }
    else if (e.reportId === 2) { state.hid.splice(3, 3, ...v.slice(0, 3)); }
    else if (e.reportId === 3) { state.hidButtons = d.getUint8(0); }
  });
}

$("master").textContent = master;
$("session").textContent = session;
$("present").onclick = () => presence(true);
$("away").onclick = () => presence(false);
if (navigator.hid) {
  $("hid").hidden = false;
  $("hid").onclick = () => connectHid().catch((e) => { $("error").textContent = String(e); });
}
connect();
setInterval(tick, 1000 / SEND_HZ);
requestAnimationFrame(show);
