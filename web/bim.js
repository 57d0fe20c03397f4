// Sites and their BIM models: upload an IFC and follow its import, browse its components by storey and
// class, pick items into a checklist, plan goal points for them and show all of it on the storey's map;
// send a Scout to inspect the checklist and follow its missions (pause, resume, abort).

import { get, post } from "./api.js";
import { StoreyMap } from "./map.js";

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
  fill("missions", missions, m => {
    const counts = {};
    for (const item of m.items) counts[item.status] = (counts[item.status] ?? 0) + 1;
    return [`${m.id} ${m.name}`, m.robot_id, m.status, `${m.goals_done} / ${m.goal_count ?? "?"}`,
            Object.entries(counts).map(([status, n]) => `${n} ${status}`).join(", "), missionControls(m)];
  });
  $("missions").querySelectorAll("tbody tr").forEach((tr, i) => { tr.dataset.missionId = missions[i].id; });
  await showInspected(missions.filter(m => m.bim_model_id === state.model?.id).at(-1));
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
  state.storeyMap.setInspected(inspected);
}

// action -> the mission statuses it applies to (app/inspection/missions.py TRANSITIONS)
const MISSION_ACTIONS = { pause: ["pending", "running"], resume: ["paused"], abort: ["pending", "running", "paused"] };

/** Pause, resume and abort as the mission's status allows, for those who may. */
function missionControls(mission) {
  const controls = document.createElement("span");
  if (document.body.dataset.canWrite !== "yes") return controls;
  for (const [action, statuses] of Object.entries(MISSION_ACTIONS)) {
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
 *  runs when an upload's import ends (the page's other tables change too: its job). */
export function initBim(onImported) {
  state.afterImport = onImported;
  state.storeyMap = new StoreyMap($("map"));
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
    missionChanged: () => reporting("checklist-status", loadMissions),
  };
}
