// Which calibration files the running arena uses, how old they are, and their reports.
"use strict";

function cell(tr, content) {
  const td = document.createElement("td");
  if (content instanceof Node) td.appendChild(content); else td.textContent = content;
  tr.appendChild(td);
  return td;
}

function fmtResiduals(r) {
  const keys = Object.keys(r || {});
  if (!keys.length) return "–";
  return keys.map((k) => k + " = " + (typeof r[k] === "number" ? (Math.round(r[k] * 1000) / 1000) : JSON.stringify(r[k]))).join(", ");
}

fetch("/api/calibration").then((r) => r.json()).then((doc) => {
  document.getElementById("config").textContent = doc.config ? "config " + doc.config : "";
  const body = document.getElementById("files");
  body.replaceChildren();
  if (!doc.files.length) {
    const tr = document.createElement("tr");
    cell(tr, "none: this arena runs on nominal camera and light models").colSpan = 4;
    body.appendChild(tr);
  }
  for (const f of doc.files) {
    const tr = document.createElement("tr");
    cell(tr, f.use + (f.kind ? " (" + f.kind + ")" : ""));
    const where = document.createElement("div");
    where.textContent = f.path;
    if (f.problem) { const p = document.createElement("div"); p.textContent = f.problem; p.style.color = "#e04848"; where.appendChild(p); }
    if (f.report) { const img = document.createElement("img"); img.src = f.report; img.alt = "report of " + f.path; where.appendChild(img); }
    cell(tr, where);
    cell(tr, f.created ? f.created + (f.age_days != null ? " (" + f.age_days + " days ago)" : "") : "–");
    cell(tr, fmtResiduals(f.residuals));
    body.appendChild(tr);
  }
}).catch((e) => { document.getElementById("files").textContent = "cannot read the calibration list: " + e; });
