// Header facts of a volume file read in the browser before it is uploaded: shape (Z, Y, X),
// dtype and spacing (x, y, z) where the format's header says them and reading them is cheap
// (a few kilobytes). The server reads the header again on upload and is the judge; formats
// not read here (.npz, .zip of slices, .raw) show their facts from the job once submitted.

const td = new TextDecoder("latin1");

async function bytes(file, start, end) {
  return new Uint8Array(await file.slice(start, end).arrayBuffer());
}

function npyDtype(descr) {
  const m = /^([<>|=])([biuf])(\d+)$/.exec(descr);
  if (!m) return descr;
  const kind = { b: "bool", i: "int", u: "uint", f: "float" }[m[2]];
  return kind === "bool" ? "bool" : `${kind}${8 * Number(m[3])}`;
}

async function npy(file) {
  const b = await bytes(file, 0, 65536);
  if (b[0] !== 0x93 || td.decode(b.subarray(1, 6)) !== "NUMPY") throw new Error("not a .npy file");
  const dv = new DataView(b.buffer);
  const v1 = b[6] === 1;
  const len = v1 ? dv.getUint16(8, true) : dv.getUint32(8, true);
  const start = v1 ? 10 : 12;
  const h = td.decode(b.subarray(start, start + len));
  const descr = /'descr':\s*'([^']+)'/.exec(h)?.[1];
  const shape = /'shape':\s*\(([^)]*)\)/.exec(h)?.[1].split(",").map((s) => s.trim()).filter(Boolean).map(Number);
  return { shape, dtype: npyDtype(descr), spacing: null };
}

function keyValues(text, sep) {
  const out = {};
  for (const line of text.split(/\r?\n/)) {
    const i = line.indexOf(sep);
    if (i > 0) out[line.slice(0, i).trim().toLowerCase()] = line.slice(i + sep.length).trim();
  }
  return out;
}

async function nrrd(file) {
  const text = td.decode(await bytes(file, 0, 65536)).split(/\r?\n\r?\n/)[0];
  if (!text.startsWith("NRRD")) throw new Error("not a NRRD file");
  const kv = keyValues(text, ":");
  const sizes = (kv.sizes || "").split(/\s+/).map(Number);
  let spacing = kv.spacings ? kv.spacings.split(/\s+/).map(Number) : null;
  if (!spacing && kv["space directions"]) {
    spacing = [...kv["space directions"].matchAll(/\(([^)]*)\)/g)].map((m) =>
      Math.hypot(...m[1].split(",").map(Number)));
  }
  return { shape: sizes.slice(0, 3).reverse(), dtype: kv.type, spacing };
}

async function metaImage(file) {
  const kv = keyValues(td.decode(await bytes(file, 0, 16384)), "=");
  const dims = (kv.dimsize || "").split(/\s+/).map(Number);
  const spacing = (kv.elementspacing || kv.elementsize || "").split(/\s+/).filter(Boolean).map(Number);
  const types = { MET_UCHAR: "uint8", MET_CHAR: "int8", MET_USHORT: "uint16", MET_SHORT: "int16",
    MET_UINT: "uint32", MET_INT: "int32", MET_FLOAT: "float32", MET_DOUBLE: "float64" };
  return { shape: dims.slice(0, 3).reverse(), dtype: types[kv.elementtype] || kv.elementtype,
    spacing: spacing.length ? spacing : null };
}

function nifti(b) {
  let dv = new DataView(b.buffer, b.byteOffset, b.byteLength);
  let le = dv.getInt32(0, true) === 348;
  if (!le && dv.getInt32(0, false) !== 348) throw new Error("not a NIfTI-1 file");
  const i16 = (o) => dv.getInt16(o, le), f32 = (o) => dv.getFloat32(o, le);
  const dim = [1, 2, 3].map((k) => i16(40 + 2 * k));
  const types = { 2: "uint8", 4: "int16", 8: "int32", 16: "float32", 64: "float64", 256: "int8",
    512: "uint16", 768: "uint32" };
  const pix = [1, 2, 3].map((k) => f32(76 + 4 * k));
  return { shape: dim.reverse(), dtype: types[i16(70)] || `NIfTI type ${i16(70)}`, spacing: pix };
}

async function gunzipHead(file, n) {
  const stream = file.stream().pipeThrough(new DecompressionStream("gzip"));
  const reader = stream.getReader();
  const out = new Uint8Array(n);
  let got = 0;
  while (got < n) {
    const { value, done } = await reader.read();
    if (done) break;
    const take = Math.min(value.length, n - got);
    out.set(value.subarray(0, take), got);
    got += take;
  }
  reader.cancel().catch(() => {});
  return out.subarray(0, got);
}

// TIFF: the first IFD's size and sample format, and the number of IFDs (pages = Z), walking
// the chain of IFD offsets (a few bytes per page).
async function tiff(file) {
  const head = await bytes(file, 0, 16);
  const le = head[0] === 0x49;
  let dv = new DataView(head.buffer);
  const magic = dv.getUint16(2, le);
  if (magic !== 42) throw new Error(magic === 43 ? "BigTIFF: facts shown after upload" : "not a TIFF file");
  let off = dv.getUint32(4, le);
  let pages = 0, first = null;
  while (off && pages < 100000) {
    const n = new DataView((await bytes(file, off, off + 2)).buffer).getUint16(0, le);
    const ifd = new DataView((await bytes(file, off + 2, off + 2 + 12 * n + 4)).buffer);
    if (!first) {
      first = {};
      for (let i = 0; i < n; i++) {
        const tag = ifd.getUint16(12 * i, le), type = ifd.getUint16(12 * i + 2, le);
        const val = type === 3 ? ifd.getUint16(12 * i + 8, le) : ifd.getUint32(12 * i + 8, le);
        first[tag] = val;
      }
    }
    off = ifd.getUint32(12 * n, le);
    pages++;
  }
  const bits = first[258] || 1, fmt = first[339] || 1;
  const kind = { 1: "uint", 2: "int", 3: "float" }[fmt] || "uint";
  return { shape: [pages, first[257], first[256]], dtype: `${kind}${bits}`, spacing: null };
}

export async function readHeader(file) {
  const name = file.name.toLowerCase();
  if (name.endsWith(".npy")) return { format: "npy", ...(await npy(file)) };
  if (name.endsWith(".nrrd")) return { format: "nrrd", ...(await nrrd(file)) };
  if (name.endsWith(".mha") || name.endsWith(".mhd")) return { format: "metaimage", ...(await metaImage(file)) };
  if (name.endsWith(".nii")) return { format: "nifti", ...nifti(await bytes(file, 0, 352)) };
  if (name.endsWith(".nii.gz")) return { format: "nifti", ...nifti(await gunzipHead(file, 352)) };
  if (name.endsWith(".tif") || name.endsWith(".tiff")) return { format: "tiff", ...(await tiff(file)) };
  return null; // .raw (shape and dtype are options), .npz, .zip: the server reads them
}
