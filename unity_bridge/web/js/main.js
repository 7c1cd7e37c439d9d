// The browser lab: wires the connection, the 3-D view, the panels, the controls and the virtual environment.
import * as THREE from 'three';
import { Connection, bridgeUrl } from './connection.js';
import { View3D } from './view3d.js';
import { Panels } from './panels.js';
import { VirtualEnv, OBJECTS } from './virtual_env.js';
import { Demo } from './demo.js';

const $ = (id) => document.getElementById(id);
const view = new View3D($('view3d'));
const panels = new Panels();
view.addObjects(OBJECTS);

let pubs = null;            // the publishers of the current connection
let lastState = null;
const healthSubs = new Map();

function onUp(ros) {
  healthSubs.clear();
  const conn = lab.conn;
  conn.topic('/dandelion/state', 'dandelion/SwarmState', { queue_length: 1 }).subscribe((m) => {
    lastState = m;
    panels.onState(m);
    view.updateState(m);
    syncTopology(m.topology);
    for (const d of m.drones) {
      if (!healthSubs.has(d.name)) {
        const t = conn.topic(`/${d.name}/health`, 'dandelion/DroneHealth');
        t.subscribe((h) => panels.onHealth(h));
        healthSubs.set(d.name, t);
      }
    }
  });
  conn.topic('/dandelion/markers', 'visualization_msgs/MarkerArray', { queue_length: 1, throttle_rate: 100 })
    .subscribe((m) => view.updateMarkers(m));
  conn.topic('/dandelion/haptics/played', 'dandelion/HapticsPlayed').subscribe((m) => panels.onHapticsPlayed(m));
  const hand = conn.topic('/dandelion/hand', 'geometry_msgs/PoseStamped');
  const proximity = conn.topic('/dandelion/proximity', 'std_msgs/Bool');
  const contact = conn.topic('/dandelion/contact', 'dandelion/Contact');
  for (const t of [hand, proximity, contact]) t.advertise();
  pubs = { hand, proximity, contact };
  env.resend();
}

function onStatus(up) {
  const el = $('connection');
  el.textContent = up ? 'connected' : 'disconnected';
  el.classList.toggle('connected', up);
  if (!up) pubs = null;
}

const env = new VirtualEnv({
  hand: (m) => pubs && pubs.hand.publish(m),
  proximity: (m) => pubs && pubs.proximity.publish(m),
  contact: (m) => pubs && pubs.contact.publish(m),
}, (text) => { $('hand-info').textContent = text; });
const demo = new Demo(env, () => (lastState ? lastState.state : null), () => { $('run-demo').textContent = 'run demo'; });
const lab = { view, panels, env, demo, conn: null };
window.lab = lab;
lab.conn = new Connection(bridgeUrl(), onUp, onStatus);

// ------------------------------------------------------------------ controls (std_srvs/Trigger services)
function call(name, type = 'std_srvs/Trigger', req = {}) {
  const out = $('service-result');
  return lab.conn.call(name, type, req)
    .then((r) => { out.textContent = `${name}: ${r.success ? 'ok' : 'refused'} ${r.message || ''}`; return r; })
    .catch((e) => { out.textContent = `${name}: ${e.message}`; });
}
function emergency() {
  if (demo.running) demo.stop();
  return call('/dandelion/emergency');
}
$('takeoff').onclick = () => call('/dandelion/takeoff');
$('land').onclick = () => call('/dandelion/land');
$('reset').onclick = () => call('/dandelion/reset');
$('emergency').onclick = emergency;
$('topology').onchange = (e) => call('/dandelion/set_topology', 'dandelion/SetTopology', { topology: e.target.value });
$('run-demo').onclick = () => {
  if (demo.running) { demo.stop(); return; }
  demo.start();
  $('run-demo').textContent = 'stop demo';
};
$('publish-hand').onchange = (e) => { env.publishHand = e.target.checked; };

function syncTopology(name) {
  const sel = $('topology');
  if (document.activeElement === sel || sel.value === name || !name) return;
  if (![...sel.options].some((o) => o.value === name)) sel.add(new Option(name));
  sel.value = name;
}

document.addEventListener('keydown', (e) => {
  if (e.key === 'Escape') { e.preventDefault(); emergency(); return; }
  if (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') return;
  if (env.keyDown(e.key.toLowerCase(), e.shiftKey)) e.preventDefault();
});
document.addEventListener('keyup', (e) => env.keyUp(e.key.toLowerCase()));

// Double-click in the view: the hand moves there, at its height.
view.renderer.domElement.addEventListener('dblclick', (e) => {
  const r = view.renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
  const ray = new THREE.Raycaster();
  ray.setFromCamera(ndc, view.camera);
  const hit = new THREE.Vector3();
  if (ray.ray.intersectPlane(new THREE.Plane(new THREE.Vector3(0, 0, 1), -env.pos[2]), hit)) env.moveTo([hit.x, hit.y, env.pos[2]]);
});

setInterval(() => { panels.drawPlot(); view.setVirtualHand(env.pos); }, 100);
