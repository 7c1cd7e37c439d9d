// The virtual environment in a Web Worker, on its own rosbridge connection: the hand stream must keep its
// 50 Hz while the page's main thread renders (headless or software WebGL can take hundreds of ms per frame,
// and the swarm node treats a hand silent for mocap_timeout_s as lost). The main thread forwards the
// keyboard, mouse, demo button and the swarm state's name; the worker publishes the hand pose, proximity
// and contacts (plain rosbridge v2 JSON: advertise + publish) and reports the hand back for display.
import { VirtualEnv } from './virtual_env.js';
import { Demo } from './demo.js';

const RECONNECT_S = 1.0;  // as connection.js (which imports roslib: import maps do not reach workers)

const TOPICS = {
  hand: ['/dandelion/hand', 'geometry_msgs/PoseStamped'],
  proximity: ['/dandelion/proximity', 'std_msgs/Bool'],
  contact: ['/dandelion/contact', 'dandelion/Contact'],
};
let url = null, ws = null, up = false, stateName = null;

function open() {
  const sock = new WebSocket(url);
  ws = sock;
  sock.onopen = () => {
    up = true;
    for (const [topic, type] of Object.values(TOPICS)) sock.send(JSON.stringify({ op: 'advertise', topic, type }));
    env.resend();
  };
  sock.onclose = () => {
    if (ws !== sock) return;
    up = false;
    setTimeout(open, RECONNECT_S * 1000);
  };
  sock.onerror = () => { try { sock.close(); } catch (e) { /* closing */ } };
}

function publish(kind, msg) {
  if (up && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ op: 'publish', topic: TOPICS[kind][0], msg }));
}

const env = new VirtualEnv({ hand: (m) => publish('hand', m), proximity: (m) => publish('proximity', m),
                             contact: (m) => publish('contact', m) },
                           (text) => postMessage({ kind: 'event', text }));
const demo = new Demo(env, () => stateName, () => postMessage({ kind: 'demo', running: false }));

onmessage = (e) => {
  const m = e.data;
  if (m.kind === 'connect') { url = m.url; open(); }
  else if (m.kind === 'keydown') env.keyDown(m.key, m.shift);
  else if (m.kind === 'keyup') env.keyUp(m.key);
  else if (m.kind === 'moveTo') env.moveTo(m.pos);
  else if (m.kind === 'state') stateName = m.state;
  else if (m.kind === 'publishHand') env.publishHand = m.on;
  else if (m.kind === 'demo') {
    if (m.run && !demo.running) { demo.start(); postMessage({ kind: 'demo', running: true }); }
    else if (!m.run && demo.running) demo.stop();
  }
};

setInterval(() => postMessage({ kind: 'hand', pos: env.pos, near: env.near, connected: up,
  touching: env.touching ? env.touching.surface : null, maxGapMs: env.maxGapMs || 0 }), 100);
