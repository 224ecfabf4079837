// Kestrel's 3-D view: the vehicles of a running simulator (frames over /ws) or of a replay
// (/replay.json), drawn with three.js; strip charts with uPlot. Frames are NED about home
// (docs/view.md); the scene is three.js's y-up: x east, y up, z south.
import * as THREE from 'three';

const CHART_WINDOW_S = 15;
const TRAIL_POINTS = 3000;
// Rotors are drawn at this fraction of their speed, so the eye can follow their sense.
const SPIN_SCALE = 0.02;
const COLOURS = [0xd8dde6, 0xb9f18c, 0xf7a6ff, 0xffe08a, 0x9ad0ff];

// What tests and the benchmark read.
const view = (window.kestrelView = {
  source: null, connected: false, messages: 0, renders: 0, renderMs: [],
  vehicles: new Map(), replay: null, errors: 0,
});

const $ = (id) => document.getElementById(id);
const deg = THREE.MathUtils.degToRad;
const ned = (n, e, d) => new THREE.Vector3(e, -d, -n);
const frd = ([f, r, d]) => new THREE.Vector3(r, -d, -f);
const AXIS_DOWN = new THREE.Vector3(0, -1, 0);
const AXIS_EAST = new THREE.Vector3(1, 0, 0);
const AXIS_NORTH = new THREE.Vector3(0, 0, -1);

// Body→NED as ZYX Euler angles (degrees), mapped into the scene.
function setAttitude(q, [roll, pitch, yaw]) {
  const qy = new THREE.Quaternion().setFromAxisAngle(AXIS_DOWN, deg(yaw));
  const qp = new THREE.Quaternion().setFromAxisAngle(AXIS_EAST, deg(pitch));
  const qr = new THREE.Quaternion().setFromAxisAngle(AXIS_NORTH, deg(roll));
  return q.copy(qy).multiply(qp).multiply(qr);
}

// ---------------------------------------------------------------------------------------- scene
const canvas = $('scene');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x26303f);
scene.fog = new THREE.Fog(0x26303f, 60, 160);
const camera = (view.camera = new THREE.PerspectiveCamera(60, 1, 0.05, 500));
scene.add(new THREE.HemisphereLight(0xdde8ff, 0x2a3340, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(20, 40, 10);
scene.add(sun);

function ground() {
  const fine = new THREE.GridHelper(100, 100, 0x3b475b, 0x323c4d);
  const coarse = new THREE.GridHelper(200, 20, 0x56657d, 0x4a5870);
  coarse.position.y = 0.002;
  const home = new THREE.Mesh(
    new THREE.RingGeometry(0.3, 0.36, 32),
    new THREE.MeshBasicMaterial({ color: 0x6ee7a8, side: THREE.DoubleSide }),
  );
  home.rotation.x = -Math.PI / 2;
  home.position.y = 0.01;
  const north = new THREE.ArrowHelper(new THREE.Vector3(0, 0, -1), new THREE.Vector3(0, 0.02, 0), 2, 0x6ee7a8, 0.4, 0.25);
  scene.add(fine, coarse, home, north);
}
ground();

function resize() {
  const w = window.innerWidth, h = window.innerHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

// A quad: X frame, rotors coloured by sense, the front arms red. `style` is solid, ghost
// (the estimate) or outline (the target).
function quadModel(info, style, colour) {
  const group = new THREE.Group();
  const rotors = [];
  const arm = Math.max(...info.rotors.map((r) => Math.hypot(r.position_frd_m[0], r.position_frd_m[1])), 0.1);
  const ghost = style === 'ghost';
  const mat = (c) => style === 'outline'
    ? new THREE.LineBasicMaterial({ color: 0xffd23f })
    : new THREE.MeshStandardMaterial({ color: c, transparent: ghost, opacity: ghost ? 0.3 : 1, depthWrite: !ghost, roughness: 0.6 });
  const part = (geometry, c) => style === 'outline'
    ? new THREE.LineSegments(new THREE.EdgesGeometry(geometry), mat(c))
    : new THREE.Mesh(geometry, mat(c));
  const body = part(new THREE.BoxGeometry(arm * 0.5, arm * 0.18, arm * 0.5), ghost ? 0x78c8ff : colour);
  group.add(body);
  const nose = part(new THREE.ConeGeometry(arm * 0.09, arm * 0.35, 12), 0xee3b3b);
  nose.rotation.x = -Math.PI / 2;
  nose.position.set(0, 0, -arm * 0.38);
  group.add(nose);
  for (const r of info.rotors) {
    const hub = frd(r.position_frd_m);
    const front = r.position_frd_m[0] > 0;
    const len = Math.hypot(hub.x, hub.z);
    const beam = part(new THREE.BoxGeometry(arm * 0.07, arm * 0.06, len), front ? 0xee3b3b : (ghost ? 0x78c8ff : 0x7d8799));
    beam.position.set(hub.x / 2, hub.y / 2, hub.z / 2);
    beam.rotation.y = Math.atan2(hub.x, hub.z);
    group.add(beam);
    if (style === 'outline') continue;
    const cw = r.spin === 'cw';
    const rotor = new THREE.Group();
    rotor.position.copy(hub).add(new THREE.Vector3(0, arm * 0.08, 0));
    const disc = new THREE.Mesh(
      new THREE.CircleGeometry(arm * 0.45, 32),
      new THREE.MeshBasicMaterial({ color: cw ? 0xff9f43 : 0x48dbfb, transparent: true, opacity: ghost ? 0.1 : 0.35, side: THREE.DoubleSide, depthWrite: false }),
    );
    disc.rotation.x = -Math.PI / 2;
    rotor.add(disc);
    if (!ghost) {
      const blades = new THREE.Mesh(new THREE.BoxGeometry(arm * 0.85, arm * 0.015, arm * 0.07), mat(cw ? 0xff9f43 : 0x48dbfb));
      rotor.add(blades);
      rotors.push({ blades, sense: cw ? -1 : 1 });
    }
    group.add(rotor);
  }
  return { group, rotors };
}

function trailLine(colour) {
  const positions = new Float32Array(TRAIL_POINTS * 3);
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(positions, 3));
  geometry.setDrawRange(0, 0);
  const line = new THREE.Line(geometry, new THREE.LineBasicMaterial({ color: colour, transparent: true, opacity: 0.7 }));
  line.frustumCulled = false;
  scene.add(line);
  return { line, positions, count: 0 };
}

function pushTrail(trail, p) {
  if (trail.count === TRAIL_POINTS) {
    trail.positions.copyWithin(0, 3);
    trail.count--;
  }
  trail.positions.set([p.x, p.y, p.z], trail.count * 3);
  trail.count++;
  trail.line.geometry.setDrawRange(0, trail.count);
  trail.line.geometry.attributes.position.needsUpdate = true;
}

function clearTrail(trail) {
  trail.count = 0;
  trail.line.geometry.setDrawRange(0, 0);
}

// The mission (places joined in flying order) and the fence: uploaded polygons and circles
// (inclusion red, exclusion orange) as posts joined at the ground and at the ceiling, the
// circle about home (FENCE_RADIUS), the ceiling at FENCE_ALT_MAX. A fence that is not enabled
// is drawn faint.
const FENCE_WALL_M = 5;
function circlePoints([n, e], r, down) {
  return Array.from({ length: 64 }, (_, k) => {
    const a = (k / 64) * 2 * Math.PI;
    return ned(n + r * Math.cos(a), e + r * Math.sin(a), down);
  });
}

function planMarks(plan, offset) {
  const group = new THREE.Group();
  const summary = { waypoints: 0, polygons: 0, circles: 0, home_radius_m: null, alt_max_m: null };
  const wps = plan.waypoints_ned_m;
  if (wps.length) {
    const pts = wps.map(([n, e, d]) => ned(n, e, d).add(offset));
    for (const p of pts) {
      // See-through, so a waypoint the camera looks past (top-down over a take-off) hides nothing.
      const m = new THREE.Mesh(new THREE.SphereGeometry(0.3, 12, 8), new THREE.MeshBasicMaterial({ color: 0x6ee7a8, transparent: true, opacity: 0.45, depthWrite: false }));
      m.position.copy(p);
      group.add(m);
    }
    const path = new THREE.Line(new THREE.BufferGeometry().setFromPoints([ned(0, 0, 0).add(offset), ...pts]), new THREE.LineDashedMaterial({ color: 0x6ee7a8, dashSize: 0.6, gapSize: 0.4 }));
    path.computeLineDistances();
    group.add(path);
    summary.waypoints = wps.length;
  }
  const f = plan.fence;
  const top = -(f.alt_max_m || FENCE_WALL_M);
  const material = (inclusion) => new THREE.LineBasicMaterial({ color: inclusion ? 0xff6b5a : 0xffa94d, transparent: true, opacity: f.enabled ? 0.95 : 0.35 });
  const loop = (pts, inclusion) => group.add(new THREE.LineLoop(new THREE.BufferGeometry().setFromPoints(pts.map((p) => p.add(offset))), material(inclusion)));
  const wall = (ne, inclusion) => {
    loop(ne.map(([n, e]) => ned(n, e, -0.05)), inclusion);
    loop(ne.map(([n, e]) => ned(n, e, top)), inclusion);
    const posts = ne.flatMap(([n, e]) => [ned(n, e, 0).add(offset), ned(n, e, top).add(offset)]);
    group.add(new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(posts), material(inclusion)));
  };
  for (const p of f.polygons) {
    if (p.vertices_ne_m.length < 3) continue;
    wall(p.vertices_ne_m, p.inclusion);
    summary.polygons++;
  }
  for (const c of f.circles) {
    loop(circlePoints(c.centre_ne_m, c.radius_m, -0.05), c.inclusion);
    loop(circlePoints(c.centre_ne_m, c.radius_m, top), c.inclusion);
    summary.circles++;
  }
  if (f.home_radius_m) {
    loop(circlePoints([0, 0], f.home_radius_m, -0.05), true);
    summary.home_radius_m = f.home_radius_m;
  }
  if (f.alt_max_m) {
    loop(circlePoints([0, 0], f.home_radius_m || 30, -f.alt_max_m), true);
    summary.alt_max_m = f.alt_max_m;
  }
  group.userData.summary = summary;
  scene.add(group);
  return group;
}

function planText(s) {
  const parts = [s.waypoints ? `mission ${s.waypoints} wp` : 'no mission'];
  const fence = [];
  if (s.polygons) fence.push(`${s.polygons} polygon${s.polygons > 1 ? 's' : ''}`);
  if (s.circles) fence.push(`${s.circles} circle${s.circles > 1 ? 's' : ''}`);
  if (s.home_radius_m) fence.push(`r ${s.home_radius_m.toFixed(0)} m`);
  if (s.alt_max_m) fence.push(`ceiling ${s.alt_max_m.toFixed(0)} m`);
  parts.push(fence.length ? `fence ${fence.join(', ')}` : 'no fence');
  return parts.join(' · ');
}

// A vehicle's plan changed (a frame's plan_revision is not the one drawn): the session again,
// one fetch at a time, and the marks of each vehicle whose plan moved redrawn.
let planFetch = null;
function refreshPlans() {
  if (planFetch) return;
  planFetch = fetch('/session.json', { cache: 'no-store' }).then((r) => r.json()).then((session) => {
    for (const info of session.vehicles) {
      const v = view.vehicles.get(info.vehicle);
      if (!v || info.plan.revision === v.info.plan.revision) continue;
      scene.remove(v.marks);
      v.info.plan = info.plan;
      v.marks = planMarks(info.plan, v.offset);
    }
  }).catch(() => { view.errors++; }).finally(() => { setTimeout(() => { planFetch = null; }, 250); });
}

// One vehicle in the scene and its recent history.
function addVehicle(info, index) {
  const colour = COLOURS[index % COLOURS.length];
  const offset = ned(...(info.scene_offset_ned_m || [0, 0, 0]));
  const truth = quadModel(info, 'solid', colour);
  const ghost = quadModel(info, 'ghost', colour);
  const target = quadModel(info, 'outline', colour);
  ghost.group.visible = false;
  target.group.visible = false;
  const wind = new THREE.ArrowHelper(new THREE.Vector3(1, 0, 0), new THREE.Vector3(), 1, 0x9ad0ff, 0.3, 0.18);
  wind.visible = false;
  scene.add(truth.group, ghost.group, target.group, wind);
  const v = {
    info, index, offset, truth, ghost, target, wind,
    trail: trailLine(colour), marks: planMarks(info.plan, offset),
    frame: null, history: [],
  };
  view.vehicles.set(info.vehicle, v);
  const option = document.createElement('option');
  option.value = info.vehicle;
  option.textContent = `${info.vehicle} (${info.airframe})`;
  $('vehicle').append(option);
  return v;
}

function clearVehicles() {
  for (const v of view.vehicles.values()) {
    scene.remove(v.truth.group, v.ghost.group, v.target.group, v.wind, v.trail.line, v.marks);
  }
  view.vehicles.clear();
  $('vehicle').replaceChildren();
}

// Places a vehicle's models at `frame`.
function pose(v, f) {
  const [n, e, d] = f.truth.position_ned_m;
  const p = ned(n, e, d).add(v.offset);
  v.truth.group.position.copy(p);
  setAttitude(v.truth.group.quaternion, f.truth.attitude_deg);
  const est = f.estimate;
  v.ghost.group.visible = !!est;
  if (est) {
    const ep = est.position_ned_m ? ned(...est.position_ned_m).add(v.offset) : p;
    v.ghost.group.position.copy(ep);
    setAttitude(v.ghost.group.quaternion, est.attitude_deg);
  }
  v.target.group.visible = !!f.target_attitude_deg;
  if (f.target_attitude_deg) {
    v.target.group.position.copy(p);
    setAttitude(v.target.group.quaternion, f.target_attitude_deg);
  }
  const w = f.wind_ned_m_s;
  const speed = w ? Math.hypot(...w) : 0;
  v.wind.visible = speed > 0.05;
  if (v.wind.visible) {
    v.wind.position.copy(p).add(new THREE.Vector3(0, 1.2, 0));
    v.wind.setDirection(ned(...w).normalize());
    v.wind.setLength(0.3 + 0.25 * speed, 0.3, 0.18);
  }
  return p;
}

// Rotor speed, rad/s: the plant's, or (replays without it) one from the PWM.
function rotorSpeed(f, i) {
  if (f.rotor_rad_s) return f.rotor_rad_s[i];
  return Math.max(0, f.pwm_us[i] - 1000) * 0.8;
}

function spin(v, f, dt) {
  v.truth.rotors.forEach((r, i) => { r.blades.rotation.y += r.sense * rotorSpeed(f, i) * SPIN_SCALE * dt; });
}

// ---------------------------------------------------------------------------------------- cameras
let cameraMode = 'chase';
const orbit = { azimuth: Math.PI * 0.75, elevation: 0.45, distance: 4, dragging: false };
for (const b of document.querySelectorAll('#cameras button')) {
  b.addEventListener('click', () => {
    cameraMode = b.dataset.camera;
    for (const o of document.querySelectorAll('#cameras button')) o.classList.toggle('on', o === b);
  });
}
canvas.addEventListener('pointerdown', (e) => { orbit.dragging = true; orbit.x = e.clientX; orbit.y = e.clientY; });
window.addEventListener('pointerup', () => { orbit.dragging = false; });
window.addEventListener('pointermove', (e) => {
  if (!orbit.dragging || cameraMode !== 'orbit') return;
  orbit.azimuth -= (e.clientX - orbit.x) * 0.008;
  orbit.elevation = Math.min(1.5, Math.max(-0.2, orbit.elevation + (e.clientY - orbit.y) * 0.006));
  orbit.x = e.clientX; orbit.y = e.clientY;
});
canvas.addEventListener('wheel', (e) => {
  orbit.distance = Math.min(80, Math.max(1, orbit.distance * (e.deltaY > 0 ? 1.1 : 0.9)));
  e.preventDefault();
}, { passive: false });

function aim(target, yawDeg) {
  if (cameraMode === 'chase') {
    const back = new THREE.Vector3(0, 0, 1).applyAxisAngle(new THREE.Vector3(0, 1, 0), -deg(yawDeg));
    camera.up.set(0, 1, 0);
    camera.position.copy(target).addScaledVector(back, 2.2).add(new THREE.Vector3(0, 0.9, 0));
  } else if (cameraMode === 'orbit') {
    const { azimuth: a, elevation: el, distance: r } = orbit;
    camera.up.set(0, 1, 0);
    camera.position.copy(target).add(new THREE.Vector3(r * Math.cos(el) * Math.sin(a), r * Math.sin(el), r * Math.cos(el) * Math.cos(a)));
  } else {
    camera.up.set(0, 0, -1);
    camera.position.copy(target).add(new THREE.Vector3(0, 14, 0));
  }
  camera.lookAt(target);
}

// ---------------------------------------------------------------------------------------- HUD, charts
const fmt = (x, digits, unit) => (x === null || x === undefined || !isFinite(x) ? '—' : `${x.toFixed(digits)}${unit}`);

function selected() {
  return view.vehicles.get(Number($('vehicle').value)) || view.vehicles.values().next().value;
}

function hud(v) {
  const f = v && v.frame;
  if (!f) return;
  const [r, p, y] = f.truth.attitude_deg;
  $('hud-roll').textContent = fmt(r, 1, '°');
  $('hud-pitch').textContent = fmt(p, 1, '°');
  $('hud-yaw').textContent = fmt(((Math.round(y) % 360) + 360) % 360, 0, '°');
  $('hud-alt').textContent = fmt(-f.truth.position_ned_m[2], 1, ' m');
  $('hud-speed').textContent = fmt(Math.hypot(f.truth.velocity_ned_m_s[0], f.truth.velocity_ned_m_s[1]), 1, ' m/s');
  $('hud-battery').textContent = f.battery_v == null ? '—' : `${f.battery_v.toFixed(1)} V ${fmt(f.battery_pct, 0, ' %')}`;
  $('hud-mode').textContent = f.mode || '—';
  const armed = $('hud-armed');
  armed.textContent = f.armed ? 'ARMED' : 'disarmed';
  armed.classList.toggle('armed', f.armed);
  $('hud-time').textContent = `t ${f.t_s.toFixed(2)} s`;
  $('hud-plan').textContent = planText(v.marks.userData.summary);
}

function chart(id, title, series) {
  const el = $(id);
  const opts = {
    width: 404, height: 58, title,
    scales: { x: { time: false } },
    legend: { show: true, live: false },
    cursor: { show: false },
    axes: [{ stroke: '#aab4c4', grid: { stroke: '#333c4c' }, size: 22 }, { stroke: '#aab4c4', grid: { stroke: '#333c4c' }, size: 50 }],
    series: [{}, ...series.map(([label, stroke, dash]) => ({ label, stroke, width: 1.5, dash, points: { show: false } }))],
  };
  return new uPlot(opts, [[], ...series.map(() => [])], el);
}
const charts = {
  roll: chart('chart-roll', 'roll, deg', [['roll', '#d8dde6'], ['target', '#ffd23f', [4, 3]]]),
  pitch: chart('chart-pitch', 'pitch, deg', [['pitch', '#d8dde6'], ['target', '#ffd23f', [4, 3]]]),
  yaw: chart('chart-yaw', 'yaw, deg', [['yaw', '#d8dde6'], ['target', '#ffd23f', [4, 3]]]),
  motors: chart('chart-motors', 'motor commands, µs', [['1', '#ff9f43'], ['2', '#48dbfb'], ['3', '#b9f18c'], ['4', '#f7a6ff']]),
};

function drawCharts(frames) {
  const t = frames.map((f) => f.t_s);
  const axis = (i) => [frames.map((f) => f.truth.attitude_deg[i]), frames.map((f) => (f.target_attitude_deg ? f.target_attitude_deg[i] : null))];
  charts.roll.setData([t, ...axis(0)]);
  charts.pitch.setData([t, ...axis(1)]);
  charts.yaw.setData([t, ...axis(2)]);
  charts.motors.setData([t, ...[0, 1, 2, 3].map((i) => frames.map((f) => f.pwm_us[i]))]);
}

// ---------------------------------------------------------------------------------------- live
function status(text, down) {
  const s = $('hud-status');
  s.textContent = text;
  s.classList.toggle('down', !!down);
}

function onFrame(f) {
  const v = view.vehicles.get(f.vehicle);
  if (!v) return;
  if (v.frame && f.t_s < v.frame.t_s - 0.5) {
    // The plant was reset (its autopilot restarted): a new flight.
    v.history.length = 0;
    clearTrail(v.trail);
  }
  v.frame = f;
  if (f.plan_revision && f.plan_revision !== v.info.plan.revision) refreshPlans();
  v.history.push(f);
  while (v.history.length && v.history[0].t_s < f.t_s - CHART_WINDOW_S) v.history.shift();
  const [n, e, d] = f.truth.position_ned_m;
  pushTrail(v.trail, ned(n, e, d).add(v.offset));
}

async function start() {
  let session;
  try {
    const r = await fetch('/session.json', { cache: 'no-store' });
    session = await r.json();
  } catch {
    status('simulator not reachable; retrying', true);
    setTimeout(start, 1000);
    return;
  }
  clearVehicles();
  view.source = session.source;
  $('hud-title').textContent = session.title;
  session.vehicles.forEach((info, i) => addVehicle(info, i));
  if (session.source === 'replay') startReplay();
  else connect();
}

function connect() {
  const ws = new WebSocket(`${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`);
  ws.onopen = () => { view.connected = true; status('live'); };
  ws.onmessage = (m) => {
    view.messages++;
    try { onFrame(JSON.parse(m.data)); } catch { view.errors++; }
  };
  ws.onclose = () => {
    // The simulator stopped or restarted: try again, with its new session.
    if (view.connected) status('simulator gone; reconnecting', true);
    view.connected = false;
    setTimeout(start, 1000);
  };
}

// ---------------------------------------------------------------------------------------- replay
function startReplay() {
  fetch('/replay.json', { cache: 'no-store' }).then((r) => r.json()).then((frames) => {
    const duration = frames.length ? frames[frames.length - 1].t_s : 0;
    const replay = (view.replay = { frames, t: frames.length ? frames[0].t_s : 0, playing: true, speed: 1, duration, shownIndex: -1 });
    $('replay').hidden = false;
    const seek = $('seek');
    seek.min = replay.t;
    seek.max = duration;
    seek.value = replay.t;
    seek.addEventListener('input', () => { replay.t = Number(seek.value); replay.shownIndex = -1; });
    $('play').addEventListener('click', () => {
      replay.playing = !replay.playing;
      $('play').textContent = replay.playing ? 'pause' : 'play';
    });
    $('speed').addEventListener('change', () => { replay.speed = Number($('speed').value); });
    status('replay');
  }).catch(() => { status('replay not readable', true); });
}

// The last frame at or before `t`.
function frameIndex(frames, t) {
  let lo = 0, hi = frames.length - 1;
  if (hi < 0 || t < frames[0].t_s) return 0;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (frames[mid].t_s <= t) lo = mid; else hi = mid - 1;
  }
  return lo;
}

function advanceReplay(dt) {
  const r = view.replay;
  if (!r || !r.frames.length) return;
  if (r.playing) {
    r.t = Math.min(r.duration, r.t + dt * r.speed);
    $('seek').value = r.t;
  }
  const i = frameIndex(r.frames, r.t);
  if (i === r.shownIndex) return;
  r.shownIndex = i;
  $('replay-time').textContent = `${r.t.toFixed(2)} s / ${r.duration.toFixed(2)} s`;
  const v = view.vehicles.get(r.frames[i].vehicle) || selected();
  if (!v) return;
  v.frame = r.frames[i];
  v.history = r.frames.slice(frameIndex(r.frames, r.t - CHART_WINDOW_S), i + 1);
  clearTrail(v.trail);
  const step = Math.max(1, Math.ceil((i + 1) / TRAIL_POINTS));
  for (let k = 0; k <= i; k += step) {
    const [n, e, d] = r.frames[k].truth.position_ned_m;
    pushTrail(v.trail, ned(n, e, d).add(v.offset));
  }
}

// ---------------------------------------------------------------------------------------- loop
// Frames drawn per second at most (`?fps=N`): 30 is smooth, and leaves the CPU of a machine
// that runs the simulator too (without a GPU, WebGL is drawn on it).
const MAX_FPS = Number(new URLSearchParams(location.search).get('fps')) || 30;
let last = performance.now();
let lastChart = 0;
function animate(now) {
  requestAnimationFrame(animate);
  if (now - last < 1000 / MAX_FPS - 2) return;
  const t0 = performance.now();
  const dt = Math.min(0.1, (now - last) / 1000);
  last = now;
  advanceReplay(dt);
  for (const v of view.vehicles.values()) {
    if (!v.frame) continue;
    pose(v, v.frame);
    spin(v, v.frame, dt);
  }
  const v = selected();
  if (v && v.frame) {
    aim(v.truth.group.position, v.frame.truth.attitude_deg[2]);
    hud(v);
    if (now - lastChart > 100) {
      drawCharts(v.history);
      lastChart = now;
    }
  } else {
    camera.position.set(4, 3, 4);
    camera.lookAt(0, 0, 0);
  }
  renderer.render(scene, camera);
  view.renders++;
  view.renderMs.push(performance.now() - t0);
  if (view.renderMs.length > 600) view.renderMs.shift();
}
requestAnimationFrame(animate);
start();
