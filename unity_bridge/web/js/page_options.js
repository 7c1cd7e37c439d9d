// The page's options, read once from its URL's query string; a value that does not parse is ignored with a
// console warning that names it, and the option keeps its default.
//   ?token=T           passed on to the bridge's websocket (connection.js), as any client authenticates
//   ?max_fps=N         the 3-D view's frame cap (view3d.js; default: 10 on software WebGL, 60 on a GPU)
//   ?predict_s=S       predicted contacts this far ahead (virtual_env.js; 0: none); default: the scene's
//   ?demo_objects=N    "run demo" visits only the first N objects (demo.js)

function positive(q, key, { integer = false, zeroOk = false } = {}) {
  const raw = q.get(key);
  if (raw === null) return undefined;
  const v = Number(raw);
  if (Number.isFinite(v) && (v > 0 || (zeroOk && v === 0)) && (!integer || Number.isInteger(v))) return v;
  console.warn(`?${key}=${raw}: not ${integer ? 'a whole number' : 'a number'} ${zeroOk ? '>= 0' : '> 0'}; ` +
               'the default stays');
  return undefined;
}

export function parsePageOptions(search) {
  const q = new URLSearchParams(search);
  return {
    token: q.get('token') || undefined,
    maxFps: positive(q, 'max_fps'),
    predictS: positive(q, 'predict_s', { zeroOk: true }),
    demoObjects: positive(q, 'demo_objects', { integer: true }),
  };
}

export const PAGE_OPTIONS = parsePageOptions(typeof window === 'undefined' ? '' : window.location.search);
