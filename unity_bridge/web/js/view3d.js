// The live 3-D view (three.js), in the ROS world frame (metres, z up): drones with name, finger and
// vibration state, their setpoints and fingertip targets (position - error), the hand, the follow
// topology's links and the geofence (from /dandelion/markers), and the virtual objects.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { PAGE_OPTIONS } from './page_options.js';

const TEXTURE_COLOURS = { soft: 0x66aaff, elastic: 0x55dd88, rigid: 0xcc9955 };

function label(text) {
  const c = document.createElement('canvas');
  c.width = 256; c.height = 64;
  const s = new THREE.Sprite(new THREE.SpriteMaterial({ map: new THREE.CanvasTexture(c), depthTest: false }));
  s.scale.set(0.24, 0.06, 1);
  s.userData.canvas = c;
  s.userData.text = null;
  setLabel(s, text);
  return s;
}

function setLabel(sprite, text) {
  if (sprite.userData.text === text) return;
  sprite.userData.text = text;
  const c = sprite.userData.canvas, g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  g.font = '28px sans-serif'; g.fillStyle = '#fff'; g.textAlign = 'center';
  g.fillText(text, c.width / 2, 40);
  sprite.material.map.needsUpdate = true;
}

const SOFTWARE_MAX_FPS = 10;   // software WebGL: the view's cap unless ?max_fps= is given
const GPU_MAX_FPS = 60;

function rendererName(renderer) {
  const gl = renderer.getContext();
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  return String(info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER));
}

export class View3D {
  constructor(el) {
    this.el = el;
    this.renderer = new THREE.WebGLRenderer({ antialias: false });
    this.renderer.setPixelRatio(1);
    el.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0x15181c);
    this.camera = new THREE.PerspectiveCamera(50, 1, 0.01, 50);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(-2.2, -1.6, 1.6);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.target.set(-0.4, 0, 0.7);
    this.scene.add(new THREE.AmbientLight(0xffffff, 0.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.2);
    sun.position.set(1, -2, 4);
    this.scene.add(sun);
    const grid = new THREE.GridHelper(4, 20, 0x445566, 0x2a3038);
    grid.rotation.x = Math.PI / 2;
    this.scene.add(grid);
    this.scene.add(new THREE.AxesHelper(0.3));
    this.drones = new Map();
    this.hand = new THREE.Mesh(new THREE.SphereGeometry(0.04, 16, 12),
      new THREE.MeshStandardMaterial({ color: 0xff66b3, transparent: true }));
    this.scene.add(this.hand);
    this.otherHands = new Map();      // SwarmState.hands after the first: name -> mesh
    this.virtualHands = new Map();    // the page's virtual hands: name ('' = default) -> mesh
    this.virtualHand = this._virtual('');
    this.lines = {};
    for (const ns of ['links', 'geofence']) {
      const geom = new THREE.BufferGeometry();
      const ln = new THREE.LineSegments(geom, new THREE.LineBasicMaterial({
        color: ns === 'links' ? 0xbbbbff : 0xff4444, transparent: true, opacity: 0.7 }));
      this.scene.add(ln);
      this.lines[ns] = ln;
    }
    this.frames = 0;
    window.addEventListener('resize', () => this.resize());
    this.resize();
    // What draws the view: a GPU, or software WebGL (SwiftShader, llvmpipe: no GPU). Software rasterizing
    // runs on the CPU, in as many threads as there are cores, beside the simulated drones and the nodes when
    // the page runs on the flight PC: there the view is capped at SOFTWARE_MAX_FPS unless ?max_fps= says
    // otherwise, so that the page never starves the links' watchdogs or the hand stream it publishes itself.
    this.glRenderer = rendererName(this.renderer);
    this.software = /swiftshader|llvmpipe|softpipe|software/i.test(this.glRenderer);
    this.maxFps = PAGE_OPTIONS.maxFps ?? (this.software ? SOFTWARE_MAX_FPS : GPU_MAX_FPS);
    // Rendering also takes at most a third of the main thread: a software frame can need 100+ ms on a
    // loaded machine, and the topics and controls must stay responsive meanwhile.
    this.nextRenderMs = 0;
    this.renderMs = 0;
    const loop = (now) => {
      requestAnimationFrame(loop);
      if (now < this.nextRenderMs) return;
      const t0 = performance.now();
      this.render();
      this.renderMs = performance.now() - t0;
      this.nextRenderMs = t0 + Math.max(3 * this.renderMs, 1000 / this.maxFps);
    };
    requestAnimationFrame(loop);
  }

  /** One line for the page: what renders the view and at most how often. */
  renderInfo() {
    return `view: ${this.software ? 'software WebGL' : 'GPU'}, at most ${this.maxFps} fps`;
  }

  resize() {
    const w = this.el.clientWidth || 800, h = this.el.clientHeight || 600;
    this.renderer.setSize(w, h);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
  }

  render() {
    this.controls.update();
    this.renderer.render(this.scene, this.camera);
    this.frames += 1;
  }

  addObjects(objects) {
    for (const o of objects) {
      const m = new THREE.Mesh(new THREE.BoxGeometry(...o.size_m),
        new THREE.MeshStandardMaterial({ color: TEXTURE_COLOURS[o.texture] || 0x999999, transparent: true,
                                         opacity: 0.55 }));
      m.position.set(...o.center_m);
      this.scene.add(m);
      const l = label(`${o.surface} (${o.texture})`);
      l.position.set(o.center_m[0], o.center_m[1], o.center_m[2] + o.size_m[2] / 2 + 0.05);
      this.scene.add(l);
      o.mesh = m;
    }
  }

  _drone(name) {
    let d = this.drones.get(name);
    if (!d) {
      d = {
        body: new THREE.Mesh(new THREE.SphereGeometry(0.045, 16, 12), new THREE.MeshStandardMaterial()),
        setpoint: new THREE.Mesh(new THREE.SphereGeometry(0.018, 10, 8),
          new THREE.MeshBasicMaterial({ color: 0xffff66, transparent: true, opacity: 0.6 })),
        target: new THREE.Mesh(new THREE.TorusGeometry(0.03, 0.005, 6, 20),
          new THREE.MeshBasicMaterial({ color: 0xff66b3 })),
        label: label(name),
      };
      for (const k of ['body', 'setpoint', 'target', 'label']) this.scene.add(d[k]);
      this.drones.set(name, d);
    }
    return d;
  }

  updateState(msg) {
    const seen = new Set();
    for (const s of msg.drones) {
      seen.add(s.name);
      const d = this._drone(s.name);
      const p = s.position, e = s.error;
      d.body.position.set(p.x, p.y, p.z);
      d.body.material.color.setHex(s.vibrating ? 0xff3333 : (s.link_up ? 0x33cc66 : 0x666666));
      d.setpoint.position.set(s.setpoint.x, s.setpoint.y, s.setpoint.z);
      d.target.position.set(p.x - e.x, p.y - e.y, p.z - e.z);
      d.label.position.set(p.x, p.y, p.z + 0.09);
      setLabel(d.label, `${s.name} ${s.finger}${s.vibrating ? ' ~' + s.vibration_freq_hz.toFixed(1) + 'Hz' : ''}`);
    }
    for (const [name, d] of this.drones) {
      const on = seen.has(name);
      for (const k of ['body', 'setpoint', 'target', 'label']) d[k].visible = on;
    }
    const h = msg.hand.position;
    this.hand.position.set(h.x, h.y, h.z);
    this.hand.material.opacity = msg.hand_valid ? 1.0 : 0.3;
    for (const hs of (msg.hands || []).slice(1)) {     // every other hand: a pink sphere as well
      let mesh = this.otherHands.get(hs.name);
      if (!mesh) {
        mesh = new THREE.Mesh(new THREE.SphereGeometry(0.04, 16, 12),
          new THREE.MeshStandardMaterial({ color: 0xff66b3, transparent: true }));
        this.scene.add(mesh);
        this.otherHands.set(hs.name, mesh);
      }
      mesh.position.set(hs.hand.position.x, hs.hand.position.y, hs.hand.position.z);
      mesh.material.opacity = hs.hand_valid ? 1.0 : 0.3;
    }
  }

  _virtual(name) {
    let mesh = this.virtualHands.get(name);
    if (!mesh) {
      mesh = new THREE.Mesh(new THREE.SphereGeometry(0.02, 12, 8),
        new THREE.MeshBasicMaterial({ color: 0xffffff, wireframe: true }));
      this.scene.add(mesh);
      this.virtualHands.set(name, mesh);
    }
    return mesh;
  }

  updateMarkers(msg) {
    for (const m of msg.markers) {
      const ln = this.lines[m.ns];
      if (!ln || m.type !== 5) continue;  // visualization_msgs/Marker LINE_LIST
      const xyz = new Float32Array(m.points.length * 3);
      m.points.forEach((q, i) => { xyz[3 * i] = q.x; xyz[3 * i + 1] = q.y; xyz[3 * i + 2] = q.z; });
      ln.geometry.setAttribute('position', new THREE.BufferAttribute(xyz, 3));
      ln.geometry.computeBoundingSphere();
    }
  }

  setVirtualHand(p, name = '') { this._virtual(name).position.set(p[0], p[1], p[2]); }
}
