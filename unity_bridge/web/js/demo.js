// "run demo": a scripted hand for the virtual environment. It approaches the objects (proximity: the
// swarm takes off), waits until the swarm follows, slides through each object forward, backward, right
// and left (12 contacts: 3 textures x 4 directions, each direction taken by the haptics node from the
// hand's velocity), and leaves (proximity off: the swarm lands). The page's ?demo_objects=N visits only the
// first N objects (N = 1: one texture's four directions, a quick run-through).
import { HAND_START_M, OBJECTS } from './virtual_env.js';

const PASS_V_M_S = 0.12;   // peak speed through an object (a contact lasts ~1.3 s: a whole sweep plays)
const MOVE_V_M_S = 0.2;    // peak speed between passes (the script's hand, dandelion.sim.session)
const REACH_M = 0.15;      // passes start and end this far from an object's centre (outside its box)

const add = (c, dx, dy) => [c[0] + dx, c[1] + dy, c[2]];

export function demoSteps(objects = OBJECTS) {
  const r = REACH_M, steps = [{ rest_s: 1.0 }];
  steps.push({ to: add(objects[0].center_m, -r, 0), v: MOVE_V_M_S });
  steps.push({ wait_state: 'FOLLOW', timeout_s: 90 }, { rest_s: 1.0 });
  objects.forEach((o, i) => {
    const c = o.center_m;
    steps.push({ to: add(c, r, 0), v: PASS_V_M_S },          // forward (+x)
               { to: add(c, -r, 0), v: PASS_V_M_S },         // backward
               { to: add(c, -r, r), v: MOVE_V_M_S }, { to: add(c, 0, r), v: MOVE_V_M_S },
               { to: add(c, 0, -r), v: PASS_V_M_S },         // right (-y)
               { to: add(c, 0, r), v: PASS_V_M_S },          // left
               { to: add(c, -r, r), v: MOVE_V_M_S });
    if (i + 1 < objects.length) steps.push({ to: add(objects[i + 1].center_m, -r, 0), v: MOVE_V_M_S });
  });
  steps.push({ to: HAND_START_M.slice(), v: MOVE_V_M_S }, { rest_s: 2.0 });
  return steps;
}

// A player for the steps: env.scripted(dt) -> hand position. Moves follow a cosine (rest to rest) profile.
export class Demo {
  constructor(env, stateName, onDone = () => {}) {
    this.env = env;
    this.stateName = stateName;   // () -> the latest SwarmState.state
    this.onDone = onDone;
    this.running = false;
    this.step = -1;
  }

  start(objectCount = OBJECTS.length) {
    this.steps = demoSteps(OBJECTS.slice(0, Math.max(1, objectCount)));
    this.step = -1;
    this.running = true;
    this.env.target = null;
    this.pos = this.env.pos.slice();
    this._next();
    this.env.scripted = (dt) => this._advance(dt);
  }

  stop() {
    this.running = false;
    this.env.scripted = null;
    this.onDone();
  }

  _next() {
    this.step += 1;
    this.t = 0;
    if (this.step >= this.steps.length) { this.stop(); return; }
    const s = this.steps[this.step];
    if (s.to) {
      this.from = this.pos.slice();
      const d = Math.hypot(...s.to.map((x, i) => x - this.from[i]));
      this.duration = d > 0 ? Math.PI * d / (2 * s.v) : 0;
    }
  }

  _advance(dt) {
    if (!this.running) return this.pos;
    const s = this.steps[this.step];
    this.t += dt;
    if (s.rest_s !== undefined) {
      if (this.t >= s.rest_s) this._next();
    } else if (s.wait_state) {
      if (this.stateName() === s.wait_state || this.t >= s.timeout_s) this._next();
    } else {
      const u = this.duration > 0 ? Math.min(this.t / this.duration, 1) : 1;
      const k = (1 - Math.cos(Math.PI * u)) / 2;
      this.pos = this.from.map((a, i) => a + (s.to[i] - a) * k);
      if (u >= 1) this._next();
    }
    return this.pos.slice();
  }
}
