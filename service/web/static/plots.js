// Histograms as SVG bar charts (the statistics JSON's bin edges and counts).
const NS = "http://www.w3.org/2000/svg";

function svgEl(tag, attrs, text) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  if (text !== undefined) el.textContent = text;
  return el;
}

function fmt(x) {
  const a = Math.abs(x);
  return a !== 0 && (a < 0.01 || a >= 1e4) ? x.toExponential(1) : String(Number(x.toPrecision(3)));
}

export function histogram({ edges, counts, title, xlabel, colour = "#3b6fd6", width = 340, height = 220 }) {
  const m = { l: 48, r: 10, t: 10, b: 38 };
  const w = width - m.l - m.r, h = height - m.t - m.b;
  const x0 = edges[0], x1 = edges[edges.length - 1];
  const ymax = Math.max(1, ...counts);
  const sx = (x) => m.l + ((x - x0) / (x1 - x0 || 1)) * w;
  const sy = (y) => m.t + h - (y / ymax) * h;
  const svg = svgEl("svg", { width, height, viewBox: `0 0 ${width} ${height}`, role: "img",
    "aria-label": title, class: "histogram" });
  counts.forEach((c, i) => {
    if (c <= 0) return;
    svg.append(svgEl("rect", { x: sx(edges[i]), y: sy(c), width: Math.max(0.5, sx(edges[i + 1]) - sx(edges[i]) - 0.5),
      height: m.t + h - sy(c), fill: colour }, undefined));
  });
  svg.append(svgEl("line", { x1: m.l, y1: m.t + h, x2: m.l + w, y2: m.t + h, stroke: "#333" }));
  svg.append(svgEl("line", { x1: m.l, y1: m.t, x2: m.l, y2: m.t + h, stroke: "#333" }));
  for (let k = 0; k <= 4; k++) {
    const x = x0 + ((x1 - x0) * k) / 4;
    svg.append(svgEl("text", { x: sx(x), y: m.t + h + 14, "text-anchor": "middle", "font-size": 11 }, fmt(x)));
    const y = (ymax * k) / 4;
    svg.append(svgEl("text", { x: m.l - 4, y: sy(y) + 4, "text-anchor": "end", "font-size": 11 }, fmt(Math.round(y))));
  }
  svg.append(svgEl("text", { x: m.l + w / 2, y: height - 4, "text-anchor": "middle", "font-size": 12 }, xlabel));
  const fig = document.createElement("figure");
  const cap = document.createElement("figcaption");
  cap.textContent = title;
  fig.append(svg, cap);
  return fig;
}
