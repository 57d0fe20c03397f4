// The site dashboard: log in with a token, offer what its role may do (a viewer sees everything and gets no
// control that changes anything; the API refuses it anyway), keep the page live over the board's WebSocket,
// and say when the API is offline.

import { ApiError, connectLive, get, onConnectivity, post, session, useToken } from "./api.js";
import { fill, initBim } from "./bim.js";

const $ = id => document.getElementById(id);
const WRITING_ROLES = new Set(["admin", "supervisor"]);
// The demo that `insitu serve --embedded` seeds (app/assembly/demo.py): a run of its plan on its arm.
const DEMO_PLAN = "demo: the paper's curved wall", DEMO_ROBOT = "kuka";

const bim = initBim(() => refresh());
let runs = [], closeLive = null;
const progress = {};  // run id -> its latest run_progress event

function showConnection(state, detail = "") {
  const badge = $("connection");
  badge.dataset.state = state;
  badge.textContent = { online: "online", offline: `API offline${detail ? `: ${detail}` : ""}`,
                        refused: "token refused", unknown: "" }[state];
}
onConnectivity((online, detail) => showConnection(online ? "online" : "offline", detail));

/** Show or take away every control that changes something (marked `data-writes`), by the token's role
 *  (none before a token is known). */
function offerControls(role) {
  const writes = WRITING_ROLES.has(role);
  document.body.dataset.role = role ?? "";
  document.body.dataset.canWrite = writes ? "yes" : "no";
  for (const control of document.querySelectorAll("[data-writes]")) {
    control.hidden = !writes;
    if ("disabled" in control && !("needs" in control.dataset)) control.disabled = !writes;
  }
  bim.updateControls();  // those that also need something picked or saved first
  $("role").textContent = !role ? "" : writes ? role : `${role}: read only`;
}

function showRuns() {
  fill("runs", runs, r => {
    const live = progress[r.id] ?? {};
    return [r.id, r.plan_id, r.robot_id, live.status ?? r.status,
            `${(live.last_completed_step ?? r.last_completed_step) + 1} / ${r.step_count}`,
            live.blocks_placed, live.step?.text, live.error ?? r.error];
  });
}

async function refresh() {
  try {
    const [robots, jobs] = await Promise.all([get("/api/v1/robots"), get("/api/v1/jobs")]);
    fill("robots", robots, r => [r.id, r.name, r.kind, r.last_seen_at]);
    fill("jobs", jobs, j => [j.id, j.kind, j.status, `${Math.round(j.progress * 100)} %`]);
    runs = await get("/api/v1/runs");
    showRuns();
    await bim.refresh();
    $("error").textContent = "";
  } catch (error) {
    $("error").textContent = error.message;
  }
}

function onLiveEvent(event) {
  if (event.type === "snapshot") {
    for (const p of event.board.runs) progress[p.run_id] = p;
    for (const robot of event.board.robots) bim.storeyMap.setRobotPose(robot.robot_id, robot.pose);
    showRuns();
  } else if (event.type === "run_progress") {
    progress[event.run_id] = event;
    if (runs.some(r => r.id === event.run_id)) showRuns(); else refresh();
  } else if (event.type === "mission_progress" || event.type === "item_status") {
    bim.missionChanged();
  } else if (event.type === "robot_pose") {
    bim.storeyMap.setRobotPose(event.robot_id, event);
  }
}

function onLiveState(state, wait_s) {
  if (state === "online") refresh();  // what changed while the API was away
  showConnection(state, state === "offline" ? `reconnecting in ${wait_s} s` : "");
}

async function logIn() {
  try {
    const me = await get("/api/v1/me");
    offerControls(me.role);
  } catch (error) {
    $("error").textContent = error instanceof ApiError && error.status === 401 ? "unknown or revoked token" : error.message;
    return;
  }
  closeLive?.();
  closeLive = connectLive(onLiveEvent, onLiveState);
}

$("login").onsubmit = event => {
  event.preventDefault();
  useToken($("token").value);
  logIn();
};

$("demo").onclick = async () => {
  const status = $("demo-status");
  try {
    const plan = (await get("/api/v1/plans")).find(p => p.name === DEMO_PLAN);
    const robot = (await get("/api/v1/robots")).find(r => r.name === DEMO_ROBOT);
    if (!plan || !robot) throw new Error("no demo here: `insitu serve --embedded` seeds it");
    const run = await post("/api/v1/runs", { plan_id: plan.id, robot_id: robot.id });
    status.textContent = `run ${run.id} started`;
    await refresh();
  } catch (error) { status.textContent = error.message; }
};

offerControls(null);
if (session.token) { $("token").value = session.token; logIn(); }
