// A finished mission's report: downloads of its JSON, CSV, printable HTML and BCF 3.0 (GET
// /api/v1/missions/{id}/report?format=...), and charts where a picture reads faster: the items' statuses
// over the mission, and each item's confidence. Plain SVG, no library.

import { get } from "./api.js";

const $ = id => document.getElementById(id);
const SVG = "http://www.w3.org/2000/svg";
export const REPORT_FORMATS = { json: "json", csv: "csv", html: "html", bcf: "bcfzip" };  // format -> file suffix
const STATUSES = ["installed", "not_installed", "false_detection", "needs_review", "unreachable"];

function svgElement(name, attributes, text) {
  const element = document.createElementNS(SVG, name);
  for (const [key, value] of Object.entries(attributes)) element.setAttribute(key, value);
  if (text !== undefined) element.textContent = text;
  return element;
}

function statusColour(status) {
  return getComputedStyle(document.documentElement).getPropertyValue(`--status-${status}`).trim();
}

/** How many items had each status after each verdict, in the order they were reached (``observed_at``):
 *  ``[{t_s, counts}]`` from the mission's start, every status counted, pending the ones not yet decided. */
export function statusesOverTime(report) {
  const items = [...report.items, ...report.false_detections];
  const start = Date.parse(report.started_at);
  const counts = Object.fromEntries(STATUSES.map(s => [s, 0]));
  let pending = report.items.length;
  const points = [{ t_s: 0, counts: { ...counts, pending } }];
  for (const item of items.toSorted((a, b) => Date.parse(a.observed_at) - Date.parse(b.observed_at))) {
    counts[item.status] += 1;
    if (item.status !== "false_detection") pending -= 1;  // a false detection is no checklist item
    points.push({ t_s: (Date.parse(item.observed_at) - start) / 1000, counts: { ...counts, pending } });
  }
  return points;
}

/** Stacked steps of the statuses' counts over the mission's seconds. */
function drawStatusesOverTime(svg, points) {
  const width = 600, height = 220, left = 40, bottom = 30, top = 10;
  const total = Math.max(1, ...points.map(p => Object.values(p.counts).reduce((a, b) => a + b, 0)));
  const end_s = Math.max(1, ...points.map(p => p.t_s));
  const x = t => left + ((width - left - 10) * t) / end_s, y = n => height - bottom - ((height - bottom - top) * n) / total;
  svg.replaceChildren();
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  const order = ["pending", ...STATUSES];
  const below = points.map(() => 0);
  for (const status of order) {
    const upper = points.map((p, i) => below[i] + p.counts[status]);
    if (upper.every((u, i) => u === below[i])) continue;
    let path = "";
    points.forEach((p, i) => {
      const next_s = points[i + 1]?.t_s ?? end_s;
      path += `${i ? "L" : "M"}${x(p.t_s)},${y(upper[i])} L${x(next_s)},${y(upper[i])} `;
    });
    for (let i = points.length - 1; i >= 0; i -= 1) {
      const next_s = points[i + 1]?.t_s ?? end_s;
      path += `L${x(next_s)},${y(below[i])} L${x(points[i].t_s)},${y(below[i])} `;
    }
    svg.append(svgElement("path", { d: `${path}Z`, fill: statusColour(status), "data-status": status }));
    upper.forEach((u, i) => { below[i] = u; });
  }
  svg.append(svgElement("line", { x1: left, y1: height - bottom, x2: width - 10, y2: height - bottom, stroke: "#333" }),
             svgElement("line", { x1: left, y1: top, x2: left, y2: height - bottom, stroke: "#333" }),
             svgElement("text", { x: left, y: height - 8, "font-size": 12 }, "0 s"),
             svgElement("text", { x: width - 10, y: height - 8, "font-size": 12, "text-anchor": "end" }, `${end_s.toFixed(0)} s`),
             svgElement("text", { x: left - 6, y: top + 10, "font-size": 12, "text-anchor": "end" }, String(total)));
}

/** One bar per item (false detections too), as long as its confidence, in its status's colour. */
function drawConfidence(svg, items) {
  const row = 18, left = 170, width = 600, height = Math.max(row, items.length * row) + 20;
  svg.replaceChildren();
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  items.forEach((item, i) => {
    const bar = (width - left - 50) * item.confidence;
    svg.append(
      svgElement("text", { x: left - 6, y: i * row + 13, "font-size": 12, "text-anchor": "end" }, (item.name || item.guid).slice(0, 26)),
      svgElement("rect", { x: left, y: i * row + 3, width: bar, height: row - 6, fill: statusColour(item.status), "data-guid": item.guid, "data-confidence": item.confidence }),
      svgElement("text", { x: left + bar + 4, y: i * row + 13, "font-size": 12 }, item.confidence.toFixed(2)));
  });
}

/** Save a report file: fetched with the token (a plain link would carry none), then handed to the browser. */
async function download(missionId, format) {
  const blob = await get(`/api/v1/missions/${missionId}/report?format=${format}`, "blob");
  const link = document.createElement("a");
  link.href = URL.createObjectURL(blob);
  link.download = `mission-${missionId}.${REPORT_FORMATS[format]}`;
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(link.href), 1000);
}

/** Show mission ``missionId``'s report (it must be completed): the downloads and the charts; the report. */
export async function showReport(missionId) {
  const report = await get(`/api/v1/missions/${missionId}/report?format=json`);
  $("report-panel").hidden = false;
  $("report-title").textContent = `of mission ${missionId} ${report.mission_name}`;
  $("report-downloads").replaceChildren(...Object.keys(REPORT_FORMATS).map(format => {
    const button = document.createElement("button");
    button.type = "button";
    button.textContent = format.toUpperCase();
    button.dataset.format = format;
    button.onclick = () => download(missionId, format).catch(error => { $("report-status").textContent = error.message; });
    return button;
  }));
  drawStatusesOverTime($("chart-statuses"), statusesOverTime(report));
  drawConfidence($("chart-confidence"), [...report.items, ...report.false_detections]);
  $("report-panel").dataset.missionId = String(missionId);
  return report;
}
