// Sites and their BIM models: upload an IFC and follow its import, browse its components by storey and
// class, pick items into a checklist, plan goal points for them and show all of it on the storey's map;
// send a Scout to inspect the checklist and follow its missions (pause, resume, abort), live; open an item
// on the map (its status, confidence, coverage, localisation error and detection crop) and a finished
// mission's report.

import { get, post } from "./api.js";
import { StoreyMap } from "./map.js";
import { showReport } from "./reports.js";

const PAGE_SIZE = 25;
const IMPORT_POLL_MS = 500;  // GET /bim/{id} while a model imports (the live board carries no job progress)
const $ = id => document.getElementById(id);

export function fill(id, rows, cells) {
  $(id).querySelector("tbody").replaceChildren(...rows.map((row, index) => {
    const tr = document.createElement("tr");
    for (const value of cells(row, index)) {
      const td = document.createElement("td");
      if (value instanceof Node) td.append(value); else td.textContent = value ?? "";
      tr.append(td);
    }
    return tr;
  }));
}

function option(value, text = value) {
  const element = document.createElement("option");
  element.value = value;
  element.textContent = text;
  return element;
}

const state = {
  model: null,        // the imported model shown
  offset: 0,
  picked: new Map(),  // guid -> component, in picking order
  components: new Map(),  // guid -> component of the model shown, asked for by a mission's items
  camera: null,       // the Scout's camera (GET /scout-camera.json)
  storeyMap: null,
  afterImport: null,  // what the page reloads when an import ends
  actions: {},        // action -> the mission statuses it applies to (GET /dashboard-actions.json)
  missions: [],       // the site's missions, as last listed
  decided: new Map(), // guid -> the latest item_status event of the mission shown
  reports: new Map(), // mission id -> its report, once opened
  shownMission: null, // the mission whose items the map shows
};

/** Show what failed in `target` instead of throwing (every handler here is a user's action). */
async function reporting(target, action) {
  try { await action(); } catch (error) { $(target).textContent = error.message; }
}

async function loadSites() {
  const sites = await get("/api/v1/sites");
  fill("sites", sites, s => [s.id, s.name]);
  const select = $("site"), chosen = select.value;
  select.replaceChildren(...sites.map(s => option(s.id, s.name)));
  if (sites.some(s => String(s.id) === chosen)) select.value = chosen;
  await Promise.all([loadModels(), loadScouts(), loadMissions()]);
}

async function loadScouts() {
  const scouts = (await get("/api/v1/robots")).filter(r => r.kind === "scout" && String(r.site_id) === $("site").value);
  $("mission-robot").replaceChildren(...scouts.map(r => option(r.id, r.name)));
  updateControls();
}

async function loadMissions() {
  if (!$("site").value) return;
  const missions = await get(`/api/v1/sites/${$("site").value}/missions`);
  state.missions = missions;
  fill("missions", missions, m => {
    const counts = {};
    for (const item of m.items) counts[item.status] = (counts[item.status] ?? 0) + 1;
    return [`${m.id} ${m.name}`, m.robot_id, m.status, `${m.goals_done} / ${m.goal_count ?? "?"}`,
            countsText(counts), missionControls(m)];
  });
  $("missions").querySelectorAll("tbody tr").forEach((tr, i) => { tr.dataset.missionId = missions[i].id; });
  state.onMissions?.(missions);
  await showInspected(missions.filter(m => m.bim_model_id === state.model?.id).at(-1));
}

const countsText = counts => Object.entries(counts).filter(([, n]) => n).map(([status, n]) => `${n} ${status}`).join(", ");

/** A mission_progress event: its row and the map's caption say it at once; a changed item count reloads the
 *  mission's items (their new statuses on the map). */
async function missionProgress(event) {
  const mission = state.missions.find(m => m.id === event.mission_id);
  if (!mission) { await loadMissions(); return; }
  const counted = JSON.stringify(event.items_by_status) !== JSON.stringify(countsOf(mission));
  Object.assign(mission, { status: event.status, goals_done: event.goals_done, goal_count: event.goal_count });
  const cells = $("missions").querySelector(`tbody tr[data-mission-id="${mission.id}"]`)?.children;
  if (cells) {
    cells[2].textContent = mission.status;
    cells[3].textContent = `${mission.goals_done} / ${mission.goal_count ?? "?"}`;
    cells[4].textContent = countsText(event.items_by_status);
    cells[5].replaceChildren(missionControls(mission));
  }
  if (mission.id === state.shownMission?.id) showMissionCaption(mission);
  state.onMissions?.(state.missions);
  if (counted || event.status === "completed") await loadMissions();
}

function countsOf(mission) {
  const counts = {};
  for (const item of mission.items) counts[item.status] = (counts[item.status] ?? 0) + 1;
  return counts;
}

function showMissionCaption(mission) {
  $("map-mission").textContent = mission
    ? `mission ${mission.id} ${mission.status}: ${mission.goals_done} / ${mission.goal_count ?? "?"} goals` : "";
  $("map").dataset.missionStatus = mission?.status ?? "";
  $("map").dataset.goalsDone = mission ? String(mission.goals_done) : "";
}

/** The inspected item under a tap on the map: its verdict from the mission's report once there is one, else
 *  from its latest item_status event, else only its status so far. */
async function showItem(guid) {
  const mission = state.shownMission;
  const item = mission.items.find(i => i.guid === guid);
  let line = state.decided.get(guid) ?? { status: item.status };
  if (mission.report_id !== null) {
    if (!state.reports.has(mission.id)) state.reports.set(mission.id, await get(`/api/v1/missions/${mission.id}/report?format=json`));
    line = state.reports.get(mission.id).items.find(i => i.guid === guid) ?? line;
  }
  const component = state.components.get(guid) ?? state.picked.get(guid);
  const number = (value, digits, unit = "") => (value === null || value === undefined ? "not measured" : `${value.toFixed(digits)}${unit}`);
  const facts = [
    ["status", line.status], ["confidence", number(line.confidence, 2)], ["coverage", number(line.coverage, 4)],
    ["localisation error", number(line.localisation_error_m, 3, " m")], ["reason", line.reason ?? ""],
  ];
  $("item-title").textContent = `${component?.name ?? guid} (${component?.ifc_class ?? ""})`;
  $("item-facts").replaceChildren(...facts.flatMap(([term, value]) => {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = term;
    dd.textContent = value;
    return [dt, dd];
  }));
  const crop = line.evidence?.crop_jpeg ?? line.evidence?.frame_jpeg;
  $("item-crop").hidden = !crop;
  if (crop) $("item-crop").src = `data:image/jpeg;base64,${crop}`;
  $("item-detail").hidden = false;
  $("item-detail").dataset.guid = guid;
}

/** The items of the model's latest mission on the map, in their status's colour (positions of items not
 *  picked here are asked for once by GUID). */
async function showInspected(mission) {
  const inspected = new Map();
  for (const item of mission?.items ?? []) {
    let component = state.picked.get(item.guid) ?? state.components.get(item.guid);
    if (!component) {
      const page = await get(`/api/v1/bim/${state.model.id}/components?q=${encodeURIComponent(item.guid)}&limit=1`);
      component = page.items[0];
      state.components.set(item.guid, component);
    }
    inspected.set(item.guid, { component, status: item.status });
  }
  if (state.shownMission?.id !== mission?.id) state.decided.clear();
  state.shownMission = mission ?? null;
  showMissionCaption(mission);
  state.storeyMap.setInspected(inspected);
}

/** Pause, resume and abort as the mission's status allows, for those who may. */
function missionControls(mission) {
  const controls = document.createElement("span");
  if (mission.report_id !== null) {  // reading it is for everyone
    const report = document.createElement("button");
    report.type = "button";
    report.textContent = "report";
    report.dataset.action = "report";
    report.onclick = () => reporting("report-status", async () => state.reports.set(mission.id, await showReport(mission.id)));
    controls.append(report);
  }
  if (document.body.dataset.canWrite !== "yes") return controls;
  for (const [action, statuses] of Object.entries(state.actions)) {
    if (!statuses.includes(mission.status)) continue;
    const button = document.createElement("button");
    button.type = "button";
    button.textContent = action;
    button.dataset.action = action;
    button.onclick = () => reporting("checklist-status", async () => {
      await post(`/api/v1/missions/${mission.id}/${action}`);
      await loadMissions();
    });
    controls.append(button);
  }
  return controls;
}

async function startMission(event) {
  event.preventDefault();
  const body = { checklist_id: Number($("checklist-status").dataset.checklistId), robot_id: Number($("mission-robot").value) };
  const mission = await post(`/api/v1/sites/${$("site").value}/missions`, body);
  $("checklist-status").textContent = `mission ${mission.id} ${mission.status}: ${mission.items.length} items`;
  await loadMissions();
}

/** Enable what needs something first: saving needs picked items, inspecting a saved checklist and a Scout. */
function updateControls() {
  const writes = document.body.dataset.canWrite === "yes";
  $("save-checklist").disabled = !writes || state.picked.size === 0;
  $("start-mission").disabled = !writes || !$("checklist-status").dataset.checklistId || !$("mission-robot").value;
}

async function loadModels() {
  if (!$("site").value) return;
  const models = await get(`/api/v1/sites/${$("site").value}/bim`);
  fill("models", models, m => {
    const open = document.createElement("button");
    open.type = "button";
    open.textContent = m.filename;
    open.dataset.action = "open";
    open.disabled = m.status !== "imported";
    open.onclick = () => reporting("import-status", () => showModel(m));
    return [m.id, open, m.status, `${Math.round(m.progress * 100)} %`];
  });
  const imported = models.filter(m => m.status === "imported");
  if (!state.model && imported.length) await showModel(imported[imported.length - 1]);
}

/** Upload the chosen file, then follow its import until it is imported (shown) or failed (told). */
async function upload(event) {
  event.preventDefault();
  const file = $("ifc-file").files[0];
  if (!file) { $("import-status").textContent = "choose an IFC file first"; return; }
  const form = new FormData();
  form.append("file", file);
  $("upload").disabled = true;
  $("import-status").textContent = `${file.name}: uploading`;
  try {
    let model = await post(`/api/v1/sites/${$("site").value}/bim`, form);
    const bar = $("import-progress");
    bar.hidden = false;
    while (model.status === "queued" || model.status === "importing") {
      bar.value = model.progress;
      $("import-status").textContent = `${model.filename}: ${model.status} ${Math.round(model.progress * 100)} %`;
      await new Promise(resolve => setTimeout(resolve, IMPORT_POLL_MS));
      model = await get(`/api/v1/bim/${model.id}`);
    }
    bar.value = model.progress;
    bar.hidden = true;
    $("import-status").textContent = model.status === "imported"
      ? `${model.filename}: imported, ${model.summary.elements} elements` : `${model.filename}: ${model.error}`;
    await state.afterImport();
    if (model.status === "imported") await showModel(model);
  } finally {
    $("upload").disabled = false;
  }
}

async function showModel(model) {
  state.model = model;
  state.offset = 0;
  state.picked.clear();
  state.components.clear();
  $("model-name").textContent = `of ${model.filename}`;
  const storeys = model.summary.storeys.map(s => s.name);
  $("storey").replaceChildren(option("", "all"), ...storeys.map(name => option(name)));
  $("map-storey").replaceChildren(...storeys.map(name => option(name)));
  const classes = Object.keys(model.summary.counts).sort();
  $("ifc-class").replaceChildren(option("", "all"), ...classes.map(name => option(name)));
  $("q").value = "";
  for (const id of ["checklist-status", "goals-status"]) $(id).textContent = "";
  delete $("checklist-status").dataset.checklistId;
  showPicked();
  await Promise.all([loadComponents(), showMap(storeys[0]), loadMissions()]);
}

async function loadComponents() {
  if (!state.model) return;
  const query = new URLSearchParams({ limit: PAGE_SIZE, offset: state.offset });
  for (const [name, id] of [["storey", "storey"], ["ifc_class", "ifc-class"], ["q", "q"]]) {
    if ($(id).value) query.set(name, $(id).value);
  }
  const page = await get(`/api/v1/bim/${state.model.id}/components?${query}`);
  fill("components", page.items, c => [pickBox(c), c.ifc_class, c.name, c.storey, c.guid]);
  $("components").querySelectorAll("tbody tr").forEach((tr, i) => {
    tr.dataset.guid = page.items[i].guid;
    tr.lastChild.className = "guid";
    tr.classList.toggle("picked", state.picked.has(page.items[i].guid));
  });
  const last = Math.min(page.offset + page.limit, page.total);
  $("page").textContent = page.total ? `${page.offset + 1}-${last} of ${page.total}` : "none match";
  Object.assign($("components-panel").dataset,  // the page shown is of this model, this many in all
                { modelId: state.model.id, modelFile: state.model.filename, total: page.total });
  $("prev").disabled = page.offset === 0;
  $("next").disabled = last >= page.total;
}

function pickBox(component) {
  const box = document.createElement("input");
  box.type = "checkbox";
  box.checked = state.picked.has(component.guid);
  box.setAttribute("aria-label", `pick ${component.name}`);
  box.onchange = () => {
    if (box.checked) state.picked.set(component.guid, component); else state.picked.delete(component.guid);
    box.closest("tr").classList.toggle("picked", box.checked);
    showPicked();
  };
  return box;
}

function showPicked() {
  const count = state.picked.size;
  $("picked-count").textContent = `${count} item${count === 1 ? "" : "s"} picked`;
  updateControls();
  $("compute-goals").disabled = count === 0;
  state.storeyMap?.setPlan([], state.picked, state.camera);
  fill("goals", [], () => []);
}

async function saveChecklist(event) {
  event.preventDefault();
  const body = {
    bim_model_id: state.model.id,
    name: $("checklist-name").value || "checklist",
    items: [...state.picked.keys()].map(guid => ({ guid, inspect_for: ["installation"] })),
  };
  const checklist = await post(`/api/v1/sites/${state.model.site_id}/checklists`, body);
  $("checklist-status").textContent = `checklist ${checklist.id} saved: ${checklist.items.length} items`;
  $("checklist-status").dataset.checklistId = checklist.id;
  updateControls();
}

/** Goal points for the picked items with the Scout's camera, listed and drawn on their storey's map. */
async function computeGoals() {
  $("compute-goals").disabled = true;
  $("goals-status").textContent = "planning...";
  try {
    state.camera ??= await fetch("/scout-camera.json").then(response => response.json());
    const plan = await post(`/api/v1/bim/${state.model.id}/goals`,
                            { items: [...state.picked.keys()], camera: state.camera });
    const unreachable = plan.unreachable.map(u => `${state.picked.get(u.guid)?.name ?? u.guid}: ${u.reason}`);
    $("goals-status").textContent = `${plan.goals.length} goals, ${plan.travel_m.toFixed(1)} m to travel`
      + (unreachable.length ? `; unreachable: ${unreachable.join(", ")}` : "");
    fill("goals", plan.goals, (goal, i) => [
      i + 1, `${goal.pose[0].toFixed(2)}, ${goal.pose[1].toFixed(2)}`,
      `${Math.round((goal.pose[2] * 180) / Math.PI)}°`,
      goal.items.map(guid => state.picked.get(guid)?.name ?? guid).join(", "),
    ]);
    $("map-storey").value = plan.storey;
    await showMap(plan.storey);
    state.storeyMap.setPlan(plan.goals, state.picked, state.camera);
  } finally {
    $("compute-goals").disabled = state.picked.size === 0;
  }
}

/** The map of the storey named `storey`, asked for by its GUID (a name may hold a "/", as duplex's "T/FDN"). */
async function showMap(storey) {
  const guid = state.model?.summary.storeys.find(s => s.name === storey)?.guid;
  if (guid) await state.storeyMap.show(state.model.id, guid, storey);
}

/** Wire the panels; `refresh()` (re)loads sites and models after a login or a reconnection; `onImported`
 *  runs when an upload's import ends (the page's other tables change too: its job); `actions` says which
 *  mission statuses allow pause, resume and abort; `onMissions(missions)` gets the site's missions whenever
 *  they change. */
export function initBim(onImported, actions, onMissions) {
  state.afterImport = onImported;
  state.actions = actions;
  state.onMissions = onMissions;
  state.storeyMap = new StoreyMap($("map"));
  $("map").onclick = event => {
    const guid = state.storeyMap.itemAt(event.clientX, event.clientY);
    if (guid) reporting("map-mission", () => showItem(guid));
  };
  $("site").onchange = () => { state.model = null; reporting("import-status", loadSites); };
  $("upload-form").onsubmit = event => reporting("import-status", () => upload(event));
  for (const id of ["storey", "ifc-class"]) {
    $(id).onchange = () => { state.offset = 0; reporting("page", loadComponents); };
  }
  let typing = null;
  $("q").oninput = () => {
    clearTimeout(typing);
    typing = setTimeout(() => { state.offset = 0; reporting("page", loadComponents); }, 250);
  };
  $("filters").onsubmit = event => event.preventDefault();
  $("prev").onclick = () => { state.offset = Math.max(0, state.offset - PAGE_SIZE); reporting("page", loadComponents); };
  $("next").onclick = () => { state.offset += PAGE_SIZE; reporting("page", loadComponents); };
  $("clear-picked").onclick = () => { state.picked.clear(); showPicked(); reporting("page", loadComponents); };
  $("checklist-form").onsubmit = event => reporting("checklist-status", () => saveChecklist(event));
  $("mission-form").onsubmit = event => reporting("checklist-status", () => startMission(event));
  $("compute-goals").onclick = () => reporting("goals-status", computeGoals);
  $("map-storey").onchange = () => reporting("goals-status", () => showMap($("map-storey").value));
  return {
    refresh: loadSites, storeyMap: state.storeyMap, updateControls,
    missionProgress: event => reporting("checklist-status", () => missionProgress(event)),
    itemDecided: event => {
      if (event.mission_id === state.shownMission?.id) state.decided.set(event.guid, event);
      reporting("checklist-status", loadMissions);
    },
  };
}
