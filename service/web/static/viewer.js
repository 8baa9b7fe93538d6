// WebGL view of a preview extract (mesher/preview.py): the boundary triangles coloured by
// patch or region, and the tets cut by a clip plane coloured by q; drag rotates, wheel zooms.

const PALETTE = [[0.90, 0.62, 0.18], [0.30, 0.55, 0.85], [0.40, 0.72, 0.35], [0.80, 0.35, 0.35],
  [0.60, 0.45, 0.80], [0.35, 0.75, 0.75], [0.85, 0.80, 0.30], [0.55, 0.55, 0.55]];

export function parseExtract(buf) {
  const magic = new TextDecoder().decode(new Uint8Array(buf, 0, 8));
  if (magic !== "BCCPREV1") throw new Error("not a preview extract");
  const n = new DataView(buf).getUint32(8, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 12, n)));
  const base = 12 + n;
  const types = { f4: Float32Array, u4: Uint32Array, u1: Uint8Array };
  const arrays = {};
  for (const [name, a] of Object.entries(header.arrays)) {
    const count = a.shape.reduce((x, y) => x * y, 1);
    arrays[name] = new types[a.dtype](buf, base + a.offset, count);
  }
  return { header, arrays };
}

// q in [0, 1] -> blue, cyan, green, yellow, red
export function qColour(q) {
  const stops = [[0.19, 0.25, 0.80], [0.15, 0.70, 0.85], [0.30, 0.75, 0.30], [0.95, 0.85, 0.20], [0.85, 0.20, 0.15]];
  const t = Math.min(Math.max(q, 0), 1) * (stops.length - 1);
  const i = Math.min(Math.floor(t), stops.length - 2), f = t - i;
  return stops[i].map((c, k) => c + (stops[i + 1][k] - c) * f);
}

const VS = `attribute vec3 pos; attribute vec3 nrm; attribute vec3 col;
uniform mat4 mvp; uniform mat4 rot; varying vec3 vCol; varying float vLight; varying vec3 vPos;
void main() { gl_Position = mvp * vec4(pos, 1.0); vPos = pos;
  vec3 n = normalize((rot * vec4(nrm, 0.0)).xyz);
  vLight = 0.35 + 0.65 * abs(dot(n, normalize(vec3(0.3, 0.5, 1.0)))); vCol = col; }`;
const FS = `precision mediump float; varying vec3 vCol; varying float vLight; varying vec3 vPos;
uniform vec4 clip; uniform float useClip;
void main() { if (useClip > 0.5 && dot(clip.xyz, vPos) < clip.w) discard;
  vec3 c = useClip > 0.5 ? mix(vCol, vec3(0.85), 0.6) : vCol;  // the cut tets stand out
  gl_FragColor = vec4(c * vLight, 1.0); }`;

function mul(a, b) { // column-major 4x4
  const o = new Float32Array(16);
  for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) {
    let s = 0;
    for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
    o[c * 4 + r] = s;
  }
  return o;
}
function perspective(fovy, aspect, near, far) {
  const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
  return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
}
function translate(x, y, z) { return new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, x, y, z, 1]); }
function rotX(a) { const c = Math.cos(a), s = Math.sin(a); return new Float32Array([1, 0, 0, 0, 0, c, s, 0, 0, -s, c, 0, 0, 0, 0, 1]); }
function rotY(a) { const c = Math.cos(a), s = Math.sin(a); return new Float32Array([c, 0, -s, 0, 0, 1, 0, 0, s, 0, c, 0, 0, 0, 0, 1]); }

// Non-indexed triangles (flat shading): positions, normals, colours.
function triangles(points, tris, colourOf) {
  const n = tris.length / 3;
  const pos = new Float32Array(n * 9), nrm = new Float32Array(n * 9), col = new Float32Array(n * 9);
  for (let t = 0; t < n; t++) {
    const a = tris[3 * t], b = tris[3 * t + 1], c = tris[3 * t + 2];
    const p = [a, b, c].map((i) => [points[3 * i], points[3 * i + 1], points[3 * i + 2]]);
    const u = [0, 1, 2].map((k) => p[1][k] - p[0][k]), v = [0, 1, 2].map((k) => p[2][k] - p[0][k]);
    const nx = u[1] * v[2] - u[2] * v[1], ny = u[2] * v[0] - u[0] * v[2], nz = u[0] * v[1] - u[1] * v[0];
    const l = Math.hypot(nx, ny, nz) || 1;
    const rgb = colourOf(t);
    for (let k = 0; k < 3; k++) {
      pos.set(p[k], 9 * t + 3 * k);
      nrm.set([nx / l, ny / l, nz / l], 9 * t + 3 * k);
      col.set(rgb, 9 * t + 3 * k);
    }
  }
  return { pos, nrm, col, count: n * 3 };
}

export class Viewer {
  constructor(canvas, extract) {
    this.canvas = canvas;
    this.x = extract;
    const gl = canvas.getContext("webgl", { preserveDrawingBuffer: true, antialias: true });
    if (!gl) throw new Error("this browser has no WebGL");
    this.gl = gl;
    gl.getExtension("OES_element_index_uint");
    const prog = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, VS], [gl.FRAGMENT_SHADER, FS]]) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(prog, s);
    }
    gl.linkProgram(prog);
    this.prog = prog;
    this.loc = Object.fromEntries(["pos", "nrm", "col"].map((a) => [a, gl.getAttribLocation(prog, a)]));
    this.uni = Object.fromEntries(["mvp", "rot", "clip", "useClip"].map((u) => [u, gl.getUniformLocation(prog, u)]));
    const { min, max } = extract.header.box;
    this.centre = min.map((v, k) => (v + max[k]) / 2);
    this.radius = Math.hypot(...min.map((v, k) => max[k] - v)) / 2 || 1;
    this.yaw = -0.6; this.pitch = 0.45; this.zoom = 1;
    this.colourBy = "patch";
    this.plane = -1;
    this.surface = null;
    this.cut = null;
    this._bindInput();
    this.setColour("patch");
  }

  names() {
    const h = this.x.header;
    return this.colourBy === "patch" ? h.patch_names : h.region_names;
  }

  setColour(by) {
    this.colourBy = by;
    const a = this.x.arrays;
    const ids = by === "patch" ? a.surface_patch : a.surface_region;
    this.surface = this._upload(this.surface, triangles(a.surface_points, a.surface_triangles,
      (t) => PALETTE[ids[t] % PALETTE.length]));
    this.draw();
  }

  // plane -1: no clip; else the index of header.clip.planes
  setPlane(i) {
    if (this.plane < 0 && i >= 0) this.faceClip();
    this.plane = i;
    const planes = this.x.header.clip.planes;
    if (i < 0 || !planes[i]) { this.cut = null; this.draw(); return; }
    const a = this.x.arrays, { first, count } = planes[i];
    const tris = new Uint32Array(count * 12);
    const faces = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]];
    for (let t = 0; t < count; t++) {
      const v = a.clip_tets.subarray(4 * (first + t), 4 * (first + t) + 4);
      faces.forEach((f, k) => tris.set([v[f[0]], v[f[1]], v[f[2]]], 12 * t + 3 * k));
    }
    const scale = this.x.header.clip.q_scale;
    this.cut = this._upload(this.cut, triangles(a.clip_points, tris,
      (t) => qColour(a.clip_q[first + Math.floor(t / 4)] / scale)));
    this.draw();
  }

  // Looks at the cut face from the clipped-away side (a little from above, for depth).
  faceClip() {
    const axis = this.x.header.clip.axis;
    if (axis === "x") { this.yaw = Math.PI / 2 - 0.35; this.pitch = 0.35; }
    else if (axis === "y") { this.yaw = -0.35; this.pitch = -Math.PI / 2 + 0.35; }
    else { this.yaw = Math.PI - 0.35; this.pitch = 0.35; }
  }

  _upload(old, geo) {
    const gl = this.gl;
    const out = old || { pos: gl.createBuffer(), nrm: gl.createBuffer(), col: gl.createBuffer() };
    for (const k of ["pos", "nrm", "col"]) {
      gl.bindBuffer(gl.ARRAY_BUFFER, out[k]);
      gl.bufferData(gl.ARRAY_BUFFER, geo[k], gl.STATIC_DRAW);
    }
    out.count = geo.count;
    return out;
  }

  _bindInput() {
    let drag = null;
    this.canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; this.canvas.setPointerCapture(e.pointerId); });
    this.canvas.addEventListener("pointerup", () => { drag = null; });
    this.canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      this.yaw += (e.clientX - drag[0]) * 0.01;
      this.pitch = Math.max(-1.5, Math.min(1.5, this.pitch + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      this.draw();
    });
    this.canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.zoom = Math.max(0.2, Math.min(20, this.zoom * Math.exp(-e.deltaY * 0.001)));
      this.draw();
    }, { passive: false });
  }

  draw() {
    const gl = this.gl, c = this.canvas;
    gl.viewport(0, 0, c.width, c.height);
    gl.clearColor(1, 1, 1, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.useProgram(this.prog);
    const rot = mul(rotX(this.pitch), rotY(this.yaw));
    const dist = (this.radius * 2.6) / this.zoom;
    const model = mul(rot, translate(-this.centre[0], -this.centre[1], -this.centre[2]));
    const view = mul(translate(0, 0, -dist), model);
    const proj = perspective(0.8, c.width / c.height, Math.max(dist - 3 * this.radius, dist * 0.01), dist + 3 * this.radius);
    gl.uniformMatrix4fv(this.uni.mvp, false, mul(proj, view));
    gl.uniformMatrix4fv(this.uni.rot, false, rot);
    const plane = this.plane >= 0 ? this.x.header.clip.planes[this.plane] : null;
    const axis = "xyz".indexOf(this.x.header.clip.axis);
    const n = [0, 0, 0];
    n[axis] = 1;
    gl.uniform4f(this.uni.clip, n[0], n[1], n[2], plane ? plane.position : 0);
    let drawn = 0;
    for (const [geo, clip] of [[this.surface, plane ? 1 : 0], [this.cut, 0]]) {
      if (!geo || !geo.count) continue;
      gl.uniform1f(this.uni.useClip, clip);
      for (const k of ["pos", "nrm", "col"]) {
        gl.bindBuffer(gl.ARRAY_BUFFER, geo[k]);
        gl.enableVertexAttribArray(this.loc[k]);
        gl.vertexAttribPointer(this.loc[k], 3, gl.FLOAT, false, 0, 0);
      }
      gl.drawArrays(gl.TRIANGLES, 0, geo.count);
      drawn += geo.count / 3;
    }
    c.dataset.triangles = String(drawn);
  }
}

export { PALETTE };
