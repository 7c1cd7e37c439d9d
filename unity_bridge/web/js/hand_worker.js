// The virtual environment in a Web Worker, on its own rosbridge connection: the hand stream must keep its
// 50 Hz while the page's main thread renders (headless or software WebGL can take hundreds of ms per frame,
// and the swarm node treats a hand silent for mocap_timeout_s as lost). The main thread forwards the
// keyboard, mouse, demo button, the swarm state's name and its hands; the worker publishes each virtual hand's
// pose, proximity and contacts (plain rosbridge v2 JSON: advertise + publish) and reports the hands back.
// One virtual hand per hand of SwarmState.hands: the default hand ('') from the start, the others (e.g. 'left')
// once the state names them, each on its own topics (virtual_env.js handTopics). The demo drives the default hand.
import { CONTACT_TOPIC, OTHER_HAND_START_M, PREDICT_AHEAD_S, VirtualEnv, handTopics } from './virtual_env.js';
import { Demo } from './demo.js';

const RECONNECT_S = 1.0;  // as connection.js (which imports roslib: import maps do not reach workers)
const POSE_TYPE = 'geometry_msgs/PoseStamped', BOOL_TYPE = 'std_msgs/Bool', CONTACT_TYPE = 'dandelion/Contact';

let url = null, ws = null, up = false, stateName = null, publishHand = true, predictAheadS = PREDICT_AHEAD_S;
const envs = new Map();     // hand name ('' = the default hand) -> VirtualEnv

function send(obj) { if (up && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj)); }

function advertise(hand) {
  const t = handTopics(hand);
  send({ op: 'advertise', topic: t.pose, type: POSE_TYPE });
  send({ op: 'advertise', topic: t.proximity, type: BOOL_TYPE });
}

function open() {
  const sock = new WebSocket(url);
  ws = sock;
  sock.onopen = () => {
    up = true;
    send({ op: 'advertise', topic: CONTACT_TOPIC, type: CONTACT_TYPE });
    for (const [hand, env] of envs) { advertise(hand); env.resend(); }
  };
  sock.onclose = () => {
    if (ws !== sock) return;
    up = false;
    setTimeout(open, RECONNECT_S * 1000);
  };
  sock.onerror = () => { try { sock.close(); } catch (e) { /* closing */ } };
}

function addHand(hand, start) {
  if (envs.has(hand)) return envs.get(hand);
  const t = handTopics(hand);
  const env = new VirtualEnv({ hand: (m) => send({ op: 'publish', topic: t.pose, msg: m }),
                               proximity: (m) => send({ op: 'publish', topic: t.proximity, msg: m }),
                               contact: (m) => send({ op: 'publish', topic: CONTACT_TOPIC, msg: m }) },
                             (text) => postMessage({ kind: 'event', text }), hand, start);
  env.publishHand = publishHand;
  env.predictAheadS = predictAheadS;
  envs.set(hand, env);
  advertise(hand);
  return env;
}

const env = addHand('');
const demo = new Demo(env, () => stateName, () => postMessage({ kind: 'demo', running: false }));
const handOf = (m) => envs.get(m.hand || '') || env;

onmessage = (e) => {
  const m = e.data;
  if (m.kind === 'connect') { url = m.url; open(); }
  else if (m.kind === 'keydown') handOf(m).keyDown(m.key, m.shift);
  else if (m.kind === 'keyup') { for (const h of envs.values()) h.keyUp(m.key); }
  else if (m.kind === 'moveTo') handOf(m).moveTo(m.pos);
  else if (m.kind === 'state') stateName = m.state;
  else if (m.kind === 'hands') m.names.forEach((name, i) => addHand(name, OTHER_HAND_START_M.map((x, k) => (k === 1 ? x * (i + 1) : x))));
  else if (m.kind === 'publishHand') { publishHand = m.on; for (const h of envs.values()) h.publishHand = m.on; }
  else if (m.kind === 'predict') { predictAheadS = m.aheadS; for (const h of envs.values()) h.predictAheadS = m.aheadS; }
  else if (m.kind === 'demo') {
    if (m.run && !demo.running) { demo.start(m.objects); postMessage({ kind: 'demo', running: true }); }
    else if (!m.run && demo.running) demo.stop();
  }
};

setInterval(() => {
  const hands = {};
  for (const [hand, h] of envs) hands[hand] = { pos: h.pos, near: h.near, touching: h.touching ? h.touching.surface : null };
  postMessage({ kind: 'hand', pos: env.pos, near: env.near, connected: up, hands,
    touching: env.touching ? env.touching.surface : null, maxGapMs: Math.max(...[...envs.values()].map((h) => h.maxGapMs || 0)) });
}, 100);
