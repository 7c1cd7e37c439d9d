// The browser lab: wires the connection, the 3-D view, the panels, the controls and the virtual environment.
import * as THREE from 'three';
import { Connection, bridgeUrl } from './connection.js';
import { PAGE_OPTIONS } from './page_options.js';
import { View3D } from './view3d.js';
import { Panels } from './panels.js';
import { OBJECTS } from './virtual_env.js';
import { StudyPanel } from './study.js';

const $ = (id) => document.getElementById(id);
const view = new View3D($('view3d'));
const panels = new Panels();
let studyCommand = null;
const study = new StudyPanel(document.getElementById('study'), (cmd) => {
  if (studyCommand) studyCommand.publish({ data: JSON.stringify(cmd) });
});
view.addObjects(OBJECTS);
$('render-info').textContent = view.renderInfo();

let lastState = null;
const healthSubs = new Map();

// SwarmState arrives at 100 Hz: every message goes to the timeline, the error plot's history and the hand
// worker (a state change at once); the text, the 3-D scene and the selects show the latest one at
// DISPLAY_HZ, since on a machine without a GPU each repaint is CPU work.
const DISPLAY_HZ = 20;
let displayTimer = null;

function showLatest() {
  displayTimer = null;
  const m = lastState;
  syncHands(m.hands || []);
  panels.showState(m);
  view.updateState(m);
  syncTopology(m.topology);
  for (const d of m.drones) {
    if (!healthSubs.has(d.name)) {
      const t = lab.conn.topic(`/${d.name}/health`, 'dandelion/DroneHealth');
      t.subscribe((h) => panels.onHealth(h));
      healthSubs.set(d.name, t);
    }
  }
}

function onUp(ros) {
  healthSubs.clear();
  const conn = lab.conn;
  conn.topic('/dandelion/state', 'dandelion/SwarmState', { queue_length: 1 }).subscribe((m) => {
    if (!lastState || lastState.state !== m.state) hand.postMessage({ kind: 'state', state: m.state });
    lastState = m;
    panels.onState(m);
    if (displayTimer === null) displayTimer = setTimeout(showLatest, 1000 / DISPLAY_HZ);
  });
  conn.topic('/dandelion/markers', 'visualization_msgs/MarkerArray', { queue_length: 1, throttle_rate: 100 })
    .subscribe((m) => view.updateMarkers(m));
  studyCommand = conn.topic('/dandelion/study/command', 'std_msgs/String');
  studyCommand.advertise();
  conn.topic('/dandelion/study/status', 'std_msgs/String').subscribe((m) => {
    try { study.onStatus(JSON.parse(m.data)); } catch (e) { console.warn('study status: ' + e); }
  });
  conn.topic('/dandelion/haptics/played', 'dandelion/HapticsPlayed').subscribe((m) => panels.onHapticsPlayed(m));
}

function onStatus(up) {
  const el = $('connection');
  el.textContent = up ? 'connected' : 'disconnected';
  el.classList.toggle('connected', up);
}

// The virtual hand and objects run in a worker with their own connection (hand_worker.js).
const hand = new Worker('/js/hand_worker.js', { type: 'module' });
const lab = { view, panels, study, conn: null, hand, demoRunning: false, handPos: null, hands: {}, handMaxGapMs: 0 };
window.lab = lab;
hand.onmessage = (e) => {
  const m = e.data;
  if (m.kind === 'event') $('hand-info').textContent = m.text;
  else if (m.kind === 'demo') {
    lab.demoRunning = m.running;
    $('run-demo').textContent = m.running ? 'stop demo' : 'run demo';
  } else if (m.kind === 'hand') {
    lab.handPos = m.pos;
    lab.hands = m.hands;
    lab.handMaxGapMs = m.maxGapMs;
    for (const [name, h] of Object.entries(m.hands)) view.setVirtualHand(h.pos, name);
  }
};
// ?predict_s=S: predicted contacts this far ahead (virtual_env.js; 0: none, as a scene without prediction).
if (PAGE_OPTIONS.predictS !== undefined) hand.postMessage({ kind: 'predict', aheadS: PAGE_OPTIONS.predictS });
hand.postMessage({ kind: 'connect', url: bridgeUrl() });
lab.conn = new Connection(bridgeUrl(), onUp, onStatus);

// ------------------------------------------------------------------ controls (std_srvs/Trigger services)
function call(name, type = 'std_srvs/Trigger', req = {}) {
  const out = $('service-result');
  return lab.conn.call(name, type, req)
    .then((r) => { out.textContent = `${name}: ${r.success ? 'ok' : 'refused'} ${r.message || ''}`; return r; })
    .catch((e) => { out.textContent = `${name}: ${e.message}`; });
}
function emergency() {
  hand.postMessage({ kind: 'demo', run: false });
  return call('/dandelion/emergency');
}
$('takeoff').onclick = () => call('/dandelion/takeoff');
$('land').onclick = () => call('/dandelion/land');
$('reset').onclick = () => call('/dandelion/reset');
$('emergency').onclick = emergency;
$('topology').onchange = (e) => call('/dandelion/set_topology', 'dandelion/SetTopology', { topology: e.target.value });
// ?demo_objects=N: the demo visits only the first N objects (demo.js).
$('run-demo').onclick = () => hand.postMessage({ kind: 'demo', run: !lab.demoRunning, objects: PAGE_OPTIONS.demoObjects });
$('publish-hand').onchange = (e) => hand.postMessage({ kind: 'publishHand', on: e.target.checked });
$('hand-select').onchange = (e) => e.target.blur();   // the keys move the chosen hand at once

// The hands of SwarmState.hands (the default hand first): one option each in the hand select (the default hand's
// value is '', as Contact.hand sends it) and one virtual hand each in the worker.
let handNames = '';
function syncHands(hands) {
  const names = hands.map((h) => h.name);
  if (!names.length || names.join(' ') === handNames) return;
  handNames = names.join(' ');
  const sel = $('hand-select'), chosen = sel.value;
  sel.replaceChildren(...names.map((n, i) => new Option(i === 0 ? `${n} (default)` : n, i === 0 ? '' : n)));
  sel.value = names.slice(1).includes(chosen) ? chosen : '';
  hand.postMessage({ kind: 'hands', names: names.slice(1) });
}
const selectedHand = () => $('hand-select').value;

function syncTopology(name) {
  const sel = $('topology');
  if (document.activeElement === sel || sel.value === name || !name) return;
  if (![...sel.options].some((o) => o.value === name)) sel.add(new Option(name));
  sel.value = name;
}

document.addEventListener('keydown', (e) => {
  if (e.key === 'Escape') { e.preventDefault(); emergency(); return; }
  if (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') return;
  hand.postMessage({ kind: 'keydown', key: e.key.toLowerCase(), shift: e.shiftKey, hand: selectedHand() });
});
document.addEventListener('keyup', (e) => hand.postMessage({ kind: 'keyup', key: e.key.toLowerCase() }));

// Double-click in the view: the hand moves there, at its height.
view.renderer.domElement.addEventListener('dblclick', (e) => {
  const r = view.renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
  const ray = new THREE.Raycaster();
  ray.setFromCamera(ndc, view.camera);
  const hit = new THREE.Vector3();
  const mine = lab.hands && lab.hands[selectedHand()];
  const z = mine ? mine.pos[2] : (lab.handPos ? lab.handPos[2] : 0.7);
  if (ray.ray.intersectPlane(new THREE.Plane(new THREE.Vector3(0, 0, 1), -z), hit)) {
    hand.postMessage({ kind: 'moveTo', pos: [hit.x, hit.y, z], hand: selectedHand() });
  }
});

setInterval(() => panels.drawPlot(), 200);
