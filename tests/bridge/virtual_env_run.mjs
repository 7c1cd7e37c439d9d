// node virtual_env_run.mjs PREDICT_S: the page's VirtualEnv (unity_bridge/web/js/virtual_env.js) in stepped time,
// no browser, no socket: a hand scripted through four moves prints, as one JSON line, every contact it sent
// ({event, surface, t_s, time_to_contact_s}). Moves (0.2 m/s, 50 Hz ticks): into the sponge and through it
// (forward), back through it (a second pass in the same volume), then towards the rubber and away before
// touching it (a prediction to cancel), then out of every volume.
import { OBJECTS, TICK_HZ, VirtualEnv } from '../../unity_bridge/web/js/virtual_env.js';

const predictS = Number(process.argv[2]);
const sent = [];
let t = 0;
const env = new VirtualEnv({ hand: () => {}, proximity: () => {},
                             contact: (m) => sent.push({ event: m.event, surface: m.surface, t_s: t,
                                                         time_to_contact_s: m.time_to_contact_s }) });
clearInterval(env.timer);   // this script is the clock
env.predictAheadS = predictS;
const sponge = OBJECTS[0].center_m, rubber = OBJECTS[1].center_m;
const dt = 1 / TICK_HZ;
function moveTo(p, v = 0.2) {
  env.scripted = () => {
    const d = p.map((x, i) => x - env.pos[i]), n = Math.hypot(...d), step = v * dt;
    return n <= step ? p.slice() : env.pos.map((x, i) => x + d[i] / n * step);
  };
  for (let k = 0; k < 10 * TICK_HZ && Math.hypot(...p.map((x, i) => x - env.pos[i])) > 1e-9; k++) {
    t += dt;
    env.tick(dt);
  }
}
env.pos = [sponge[0] - 0.15, sponge[1], sponge[2]];
env.prev = env.pos.slice();
moveTo([sponge[0] + 0.15, sponge[1], sponge[2]]);      // forward through the sponge
moveTo([sponge[0] - 0.15, sponge[1], sponge[2]]);      // backward: a second pass in the same volume
moveTo([rubber[0] - 0.15, rubber[1], rubber[2]]);      // into the rubber's volume, in front of it
moveTo([rubber[0] - 0.095, rubber[1], rubber[2]]);     // towards it, stopping 15 mm short of its face
moveTo([rubber[0] - 0.15, rubber[1] - 0.3, rubber[2]]); // and away, out of its volume
moveTo([-0.85, 0.0, 0.7]);
console.log(JSON.stringify(sent));
