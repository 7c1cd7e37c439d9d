// The side panels: the swarm state and its timeline (each transition with the event that caused it), each
// drone's tracking error over the last 30 s, the drones' health, and the haptic patterns played.
export const PLOT_WINDOW_S = 30;
const COLOURS = ['#4cf', '#fc4', '#f6a', '#8f8', '#c8f', '#f84', '#6ff', '#ff8', '#aaf', '#faa'];
const MAX_ROWS = 500;

function stampS(h) { return h.stamp.secs + h.stamp.nsecs * 1e-9; }

// A text node rewritten with the same text still invalidates the layout: write only what changed.
function setText(el, text) { if (el.textContent !== text) el.textContent = text; }

function clock(t) { return new Date(t * 1000).toISOString().slice(11, 21); }

export class Panels {
  constructor(doc = document) {
    this.doc = doc;
    this.stateEl = doc.getElementById('state');
    this.infoEl = doc.getElementById('state-info');
    this.handsEl = doc.getElementById('hands');
    this.timeline = doc.getElementById('timeline');
    this.plot = doc.getElementById('error-plot');
    this.health = doc.querySelector('#health tbody');
    this.hapticsLog = doc.getElementById('haptics-log');
    this.lastState = null;
    this.errors = new Map();   // drone name -> [[t_s, |error| m], ...]
    this.healthRows = new Map();
  }

  // Every SwarmState (100 Hz): the timeline (no state is missed, however short) and the error history.
  onState(msg) {
    const t = stampS(msg.header);
    if (msg.state !== this.lastState) {
      const li = this.doc.createElement('li');
      li.textContent = `${clock(t)} ${msg.state}  (${msg.last_event || 'start'})`;
      li.dataset.state = msg.state;
      this.timeline.appendChild(li);
      while (this.timeline.children.length > MAX_ROWS) this.timeline.firstChild.remove();
      this.timeline.scrollTop = this.timeline.scrollHeight;
      this.lastState = msg.state;
      this.stateEl.textContent = msg.state;
    }
    for (const d of msg.drones) {
      let row = this.errors.get(d.name);
      if (!row) { row = []; this.errors.set(d.name, row); }
      row.push([t, Math.hypot(d.error.x, d.error.y, d.error.z)]);
      while (row.length && row[0][0] < t - PLOT_WINDOW_S) row.shift();
    }
    this.now = t;
  }

  // The text of the latest state, at the page's display rate (main.js): each write that changes the page
  // costs a repaint, which software rendering does on the CPU.
  showState(msg) {
    setText(this.infoEl, `${msg.topology}, ${msg.state_age_s.toFixed(1)} s; hand ${msg.hand_valid ? 'tracked' : 'LOST'}`);
    // With several hands, each hand's session (SwarmState.hands, the default hand first); the fields above are
    // the default hand's.
    const hands = msg.hands || [];
    setText(this.handsEl, hands.length > 1
      ? hands.map((h) => `${h.name} ${h.state}${h.hand_valid ? '' : ' (hand LOST)'}`).join(' | ') : '');
    for (const d of msg.drones) {
      setText(this._healthRow(d.name).finger, hands.length > 1 && d.hand ? `${d.hand} ${d.finger}` : d.finger);
    }
  }

  drawPlot() {
    const c = this.plot, g = c.getContext('2d');
    g.clearRect(0, 0, c.width, c.height);
    if (this.now === undefined) return;
    let top = 0.05;
    for (const row of this.errors.values()) for (const [, e] of row) if (Number.isFinite(e)) top = Math.max(top, e);
    g.fillStyle = '#789'; g.font = '10px monospace';
    g.fillText(`${top.toFixed(3)} m`, 2, 10);
    g.fillText(`-${PLOT_WINDOW_S} s`, 2, c.height - 2);
    let i = 0;
    for (const [name, row] of this.errors) {
      g.strokeStyle = COLOURS[i % COLOURS.length];
      g.beginPath();
      let first = true;
      for (const [t, e] of row) {
        if (!Number.isFinite(e)) { first = true; continue; }
        const x = c.width * (1 - (this.now - t) / PLOT_WINDOW_S), y = c.height * (1 - e / top);
        if (first) g.moveTo(x, y); else g.lineTo(x, y);
        first = false;
      }
      g.stroke();
      g.fillStyle = g.strokeStyle;
      g.fillText(name, c.width - 40, 12 + 11 * i);
      i += 1;
    }
  }

  _healthRow(name) {
    let r = this.healthRows.get(name);
    if (!r) {
      const tr = this.doc.createElement('tr');
      r = {};
      for (const k of ['name', 'finger', 'link', 'battery', 'vibration', 'health']) {
        r[k] = this.doc.createElement('td');
        tr.appendChild(r[k]);
      }
      r.name.textContent = name;
      this.health.appendChild(tr);
      this.healthRows.set(name, r);
    }
    return r;
  }

  onHealth(msg) {
    const r = this._healthRow(msg.name);
    setText(r.link, msg.link_up ? 'up' : msg.link_state);
    setText(r.battery, `${msg.battery_v.toFixed(2)} V` + ['', ' LOW', ' CRITICAL'][msg.battery_state]);
    setText(r.vibration, `${msg.vibration_actuator || '?'}/${msg.vibration_mode}`);
    setText(r.health, msg.health);
  }

  onHapticsPlayed(msg) {
    const li = this.doc.createElement('li');
    // Onsets: seconds after the contact's BEGIN; a finger's sent onset is null (NaN) if it never went out.
    const fmt = (v) => (v === null || !Number.isFinite(v) ? '-' : v.toFixed(3));
    const planned = msg.planned_onset_s.map(fmt).join(' ');
    const sent = msg.sent_onset_s.map(fmt).join(' ');
    li.dataset.pattern = msg.pattern;
    li.dataset.hand = msg.hand || '';
    li.textContent = `${msg.hand ? msg.hand + ': ' : ''}${msg.pattern || '(refused)'} ${msg.texture}/${msg.direction} ${+msg.freq_hz.toPrecision(3)} Hz ` +
      `[${msg.fingers.join(',')}] planned ${planned} sent ${sent}`;
    this.hapticsLog.appendChild(li);
    this.hapticsLog.scrollTop = this.hapticsLog.scrollHeight;
  }
}
