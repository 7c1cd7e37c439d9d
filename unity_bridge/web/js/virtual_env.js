// The virtual environment: the page plays the Unity side. A virtual hand (keyboard, or the scripted demo) is
// published on its hand's pose topic (/dandelion/hand for the default hand) as HandPosePublisher.cs does
// (geometry_msgs/PoseStamped, frame "world", at a physics rate of 50 Hz); objects named after surfaces in
// config/haptics.yaml give proximity (std_msgs/Bool on change, as trigger volumes do) and contact BEGIN/END
// (dandelion/Contact, direction "" and the hand's velocity, Contact.hand the hand's name, as ContactPublisher.cs
// sends on collision enter/exit). Predicted contacts as ContactPublisher.cs sends them (its ContactPredictor's
// rules): inside an object's proximity volume, a hand moving at MIN_APPROACH_M_S or more whose straight path
// meets the object's box within predictAheadS sends one BEGIN with time_to_contact_s = distance / speed per
// approach; the touch then sends the real BEGIN (0), which corrects it; leaving the volume without touching
// sends END (cancel). After a touch ends, the next approach in the same volume is predicted again.
export const TICK_HZ = 50;
export const PREDICT_AHEAD_S = 0.15;   // ContactPublisher.PredictAheadS; the page's ?predict_s= (0: off)
export const MIN_APPROACH_M_S = 0.05;  // ContactPublisher.MinApproachSpeed
export const PROXIMITY_M = 0.2;     // a trigger volume this far around each object
export const HAND_START_M = [-0.85, 0.0, 0.7];
export const OTHER_HAND_START_M = [-0.85, 0.3, 0.7];   // a second hand (e.g. left) starts 0.3 m to the left
export const OBJECTS = [            // surface (haptics.yaml `surfaces`) -> texture
  { surface: 'sponge', texture: 'soft', center_m: [-0.5, 0.3, 0.7], size_m: [0.16, 0.16, 0.06] },
  { surface: 'rubber', texture: 'elastic', center_m: [-0.5, 0.0, 0.7], size_m: [0.16, 0.16, 0.06] },
  { surface: 'wood', texture: 'rigid', center_m: [-0.5, -0.3, 0.7], size_m: [0.16, 0.16, 0.06] },
];
const KEYS = { w: [1, 0, 0], s: [-1, 0, 0], a: [0, 1, 0], d: [0, -1, 0], r: [0, 0, 1], f: [0, 0, -1] };

// A hand's topics by dandelion's contract (src/dandelion/ros/contract.py hand_topics): the default hand ('')
// keeps the one-hand names, hand <name> has /dandelion/<name>/hand and /dandelion/<name>/proximity. Contacts
// of every hand share /dandelion/contact, Contact.hand naming the hand ('' = the default).
export const CONTACT_TOPIC = '/dandelion/contact';
export function handTopics(hand = '') {
  return hand ? { pose: `/dandelion/${hand}/hand`, proximity: `/dandelion/${hand}/proximity` }
    : { pose: '/dandelion/hand', proximity: '/dandelion/proximity' };
}

export function stampNow(nowMs = Date.now()) {
  return { secs: Math.floor(nowMs / 1000), nsecs: Math.round((nowMs % 1000) * 1e6) };
}

// Distance from point p to the object's box (0 inside).
export function boxDistance(o, p) {
  let d2 = 0;
  for (let i = 0; i < 3; i++) {
    const e = Math.max(Math.abs(p[i] - o.center_m[i]) - o.size_m[i] / 2, 0);
    d2 += e * e;
  }
  return Math.sqrt(d2);
}

// Distance along the unit direction u from point p to where the ray enters the object's box: 0 inside,
// Infinity if it misses (the slab method).
export function rayBoxDistance(o, p, u) {
  let near = 0, far = Infinity;
  for (let i = 0; i < 3; i++) {
    const lo = o.center_m[i] - o.size_m[i] / 2, hi = o.center_m[i] + o.size_m[i] / 2;
    if (Math.abs(u[i]) < 1e-12) {
      if (p[i] < lo || p[i] > hi) return Infinity;
      continue;
    }
    let t0 = (lo - p[i]) / u[i], t1 = (hi - p[i]) / u[i];
    if (t0 > t1) [t0, t1] = [t1, t0];
    near = Math.max(near, t0);
    far = Math.min(far, t1);
    if (near > far) return Infinity;
  }
  return near;
}

export class VirtualEnv {
  // publish: {hand(msg), proximity(msg), contact(msg)}, each a no-op while disconnected. hand: the hands.yaml
  // name ('' = the default hand), sent as Contact.hand; start: where the hand begins.
  constructor(publish, onEvent = () => {}, hand = '', start = HAND_START_M) {
    this.publish = publish;
    this.onEvent = onEvent;
    this.hand = hand;
    this.pos = start.slice();
    this.prev = this.pos.slice();
    this.vel = [0, 0, 0];
    this.keys = new Set();
    this.fast = false;
    this.target = null;          // a point the hand moves to (mouse), or null
    this.scripted = null;        // (dt) => position, while the demo plays
    this.near = false;
    this.touching = null;        // the object in contact, or null
    this.predictAheadS = PREDICT_AHEAD_S;
    this.approach = null;        // {object, predicted, touched}: the proximity volume the hand is in
    this.publishHand = true;
    this.events = [];            // what was sent: {kind, ...}
    this.timer = setInterval(() => this.tick(1 / TICK_HZ), 1000 / TICK_HZ);
  }

  keyDown(k, shift) { if (KEYS[k]) { this.keys.add(k); this.fast = shift; this.target = null; return true; } return false; }
  keyUp(k) { this.keys.delete(k); }
  moveTo(p) { this.target = p.slice(); }

  tick(dt) {
    const nowMs = performance.now();
    if (this.lastTickMs !== undefined) this.maxGapMs = Math.max(this.maxGapMs || 0, nowMs - this.lastTickMs);
    this.lastTickMs = nowMs;
    if (this.scripted) {
      this.pos = this.scripted(dt);
    } else if (this.keys.size) {
      const v = this.fast ? 0.5 : 0.2;
      for (const k of this.keys) for (let i = 0; i < 3; i++) this.pos[i] += KEYS[k][i] * v * dt;
    } else if (this.target) {
      const d = this.target.map((t, i) => t - this.pos[i]), n = Math.hypot(...d), step = 0.2 * dt;
      if (n <= step) { this.pos = this.target; this.target = null; } else for (let i = 0; i < 3; i++) this.pos[i] += d[i] / n * step;
    }
    this.pos[2] = Math.min(Math.max(this.pos[2], 0.2), 1.8);
    this.vel = this.pos.map((p, i) => (p - this.prev[i]) / dt);
    this.prev = this.pos.slice();
    const stamp = stampNow();
    if (this.publishHand) {
      this.publish.hand({ header: { stamp, frame_id: 'world' },
        pose: { position: { x: this.pos[0], y: this.pos[1], z: this.pos[2] }, orientation: { x: 0, y: 0, z: 0, w: 1 } } });
    }
    const volume = OBJECTS.find((o) => boxDistance(o, this.pos) <= PROXIMITY_M) || null;
    const near = volume !== null;
    if (near !== this.near) { this.near = near; this.sendProximity(); }
    this.predict(volume, stamp);
    const inside = OBJECTS.find((o) => boxDistance(o, this.pos) === 0) || null;
    if (inside !== this.touching) {
      if (this.touching) this.sendContact(1, this.touching, stamp);
      if (inside) this.sendContact(0, inside, stamp);
      this.touching = inside;
    }
  }

  // The predicted contact of this tick, if any (the rules at the top of this file).
  predict(volume, stamp) {
    const a = this.approach;
    if (!a || a.object !== volume) {
      if (a && a.predicted && !a.touched) this.sendContact(1, a.object, stamp);   // cancel: never touched
      this.approach = volume ? { object: volume, predicted: false, touched: false } : null;
    }
    const b = this.approach;
    if (!b || b.predicted || this.touching === b.object || !(this.predictAheadS > 0)) return;
    const speed = Math.hypot(...this.vel);
    if (!Number.isFinite(speed) || speed < MIN_APPROACH_M_S) return;
    const d = rayBoxDistance(b.object, this.pos, this.vel.map((x) => x / speed));
    if (d > 0 && d / speed < this.predictAheadS) {
      b.predicted = true;
      b.touched = false;
      this.sendContact(0, b.object, stamp, d / speed);
    }
  }

  sendProximity() {
    this.publish.proximity({ data: this.near });
    this.events.push({ kind: 'proximity', value: this.near, hand: this.hand });
    this.onEvent(`${this.hand ? this.hand + ' ' : ''}proximity ${this.near}`);
  }

  // After a reconnection: Unity's trigger state is re-sent so the swarm node knows it.
  resend() { if (this.near) this.sendProximity(); }

  // event 0 BEGIN, 1 END; timeToContactS > 0: a predicted BEGIN.
  sendContact(event, o, stamp, timeToContactS = 0) {
    const v = this.vel;
    const a = this.approach;
    if (a && a.object === o && timeToContactS === 0) {
      if (event === 0 && a.predicted) a.touched = true;
      else if (event === 1 && a.touched) { a.predicted = false; a.touched = false; }   // the next pass: predict again
    }
    this.publish.contact({ header: { stamp, frame_id: 'world' }, event, surface: o.surface, direction: '',
      hand_velocity: { x: v[0], y: v[1], z: v[2] }, fingers: [], hand: this.hand, time_to_contact_s: timeToContactS });
    this.events.push({ kind: 'contact', event, surface: o.surface, hand: this.hand, time_to_contact_s: timeToContactS });
    const what = event === 0 ? (timeToContactS > 0 ? `BEGIN in ${timeToContactS.toFixed(3)} s (predicted)` : 'BEGIN') : 'END';
    this.onEvent(`${this.hand ? this.hand + ' ' : ''}contact ${what} ${o.surface} v=(${v.map((x) => x.toFixed(2)).join(', ')})`);
  }
}
