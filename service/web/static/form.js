// The options form, generated from the MeshOptions schema of the API's OpenAPI document: the
// names, defaults, bounds and help texts are those of mesher/options.py, typed nowhere else.

function variants(prop) {
  const list = prop.anyOf || [prop];
  return { nullable: list.some((v) => v.type === "null"), types: list.filter((v) => v.type !== "null") };
}

function bounds(v) {
  const parts = [];
  if (v.exclusiveMinimum !== undefined) parts.push(`> ${v.exclusiveMinimum}`);
  if (v.minimum !== undefined) parts.push(`≥ ${v.minimum}`);
  if (v.exclusiveMaximum !== undefined) parts.push(`< ${v.exclusiveMaximum}`);
  if (v.maximum !== undefined) parts.push(`≤ ${v.maximum}`);
  return parts.join(", ");
}

function numberInput(v, placeholder) {
  const el = document.createElement("input");
  el.type = "number";
  el.step = v.type === "integer" ? "1" : "any";
  if (v.minimum !== undefined) el.min = v.minimum;
  if (v.maximum !== undefined) el.max = v.maximum;
  if (placeholder !== undefined) el.placeholder = placeholder;
  return el;
}

// One field: {el, read() -> value | undefined (= leave the option out)}
function field(name, prop) {
  const { nullable, types } = variants(prop);
  const t = types[0] || {};
  const dflt = prop.default;
  const holder = nullable ? "default" : String(dflt ?? "");
  if (t.type === "boolean") {
    const el = document.createElement("input");
    el.type = "checkbox";
    el.checked = Boolean(dflt);
    return { el, read: () => (el.checked !== Boolean(dflt) ? el.checked : undefined) };
  }
  if (types.length === 1 && t.enum) {
    const el = document.createElement("select");
    if (nullable) el.append(new Option("(default)", ""));
    for (const v of t.enum) el.append(new Option(v, v, false, v === dflt));
    return { el, read: () => (el.value === "" || el.value === dflt ? undefined : el.value) };
  }
  if (t.type === "array" && t.prefixItems) {
    const el = document.createElement("span");
    el.className = "tuple";
    const inputs = t.prefixItems.map((v) => numberInput(v, nullable ? "–" : ""));
    el.append(...inputs);
    return { el, read: () => {
      const vals = inputs.map((i) => i.value.trim());
      if (vals.every((s) => s === "")) return undefined;
      return vals.map((s) => (s === "" ? null : Number(s)));
    } };
  }
  if (t.type === "array") {
    const el = document.createElement("input");
    el.placeholder = "comma-separated";
    return { el, read: () => {
      const s = el.value.trim();
      return s === "" ? undefined : s.split(/[\s,]+/).filter(Boolean).map(Number);
    } };
  }
  if (t.type === "number" || t.type === "integer") {
    if (types.length > 1) { // a number or named choices (threshold: a value or "otsu")
      const el = document.createElement("input");
      const consts = types.filter((v) => v.const !== undefined).map((v) => v.const);
      const list = document.createElement("datalist");
      list.id = `dl-${name}`;
      for (const c of consts) list.append(new Option(c, c));
      el.setAttribute("list", list.id);
      el.placeholder = `number or ${consts.join(", ")}`;
      el.after(list);
      return { el, extra: list, read: () => {
        const s = el.value.trim();
        if (s === "") return undefined;
        return consts.includes(s) ? s : Number(s);
      } };
    }
    const el = numberInput(t, holder);
    return { el, read: () => {
      const s = el.value.trim();
      if (s === "" || (!nullable && Number(s) === dflt)) return undefined;
      return Number(s);
    } };
  }
  const el = document.createElement("input");
  if (t.enum) el.placeholder = t.enum.join(" | ");
  else el.placeholder = holder;
  return { el, read: () => { const s = el.value.trim(); return s === "" ? undefined : s; } };
}

export function resolve(spec, schema) {
  const ref = schema.$ref;
  return ref ? spec.components.schemas[ref.split("/").pop()] : schema;
}

export class OptionsForm {
  constructor(form, schema) {
    this.form = form;
    this.fields = {};
    for (const [name, prop] of Object.entries(schema.properties)) {
      const f = field(name, prop);
      const row = document.createElement("div");
      row.className = "opt";
      row.dataset.field = `options.${name}`;
      const label = document.createElement("label");
      label.textContent = name;
      f.el.name = name;
      f.el.id = `opt-${name}`;
      label.htmlFor = f.el.id;
      const help = document.createElement("div");
      help.className = "help";
      const { types } = variants(prop);
      const b = types.map(bounds).filter(Boolean).join("; ");
      help.textContent = (prop.description || "") + (b ? ` (${b})` : "");
      const err = document.createElement("div");
      err.className = "error";
      row.append(label, f.el, help, err);
      if (f.extra) row.append(f.extra);
      form.append(row);
      this.fields[name] = f;
    }
  }
  value() {
    const out = {};
    for (const [name, f] of Object.entries(this.fields)) {
      const v = f.read();
      if (v !== undefined) out[name] = v;
    }
    return out;
  }
  set(name, value) {
    const f = this.fields[name];
    if (f && f.el.tagName !== "SPAN") {
      if (f.el.type === "checkbox") f.el.checked = Boolean(value); else f.el.value = String(value);
    }
  }
  clearErrors() {
    for (const row of this.form.querySelectorAll(".opt")) {
      row.classList.remove("invalid");
      row.querySelector(".error").textContent = "";
    }
  }
  // Shows an error next to its option; false when the field is not an option.
  showError(fieldPath, message) {
    const m = /^options\.([A-Za-z_]+)/.exec(fieldPath || "");
    const row = m && this.form.querySelector(`.opt[data-field="options.${m[1]}"]`);
    if (!row) return false;
    row.classList.add("invalid");
    row.querySelector(".error").textContent = `${fieldPath}: ${message}`;
    return true;
  }
}
