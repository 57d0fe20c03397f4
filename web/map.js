// A storey's occupancy map on a canvas, in the building frame: the PNG of GET /bim/{id}/maps/{storey}
// placed by its YAML (origin = the image's lower-left corner, resolution in metres per cell), with the goal
// points and their viewing cones, the picked items and the robots' live poses drawn over it.

import { get } from "./api.js";

const COLOURS = { goal: "#e6007e", cone: "rgba(230, 0, 126, 0.18)", item: "#0a7d2c", robot: "#1f5fd1" };
/** The colour of an item status, as the legend shows it (web/style.css `--status-*`). */
function statusColour(status) {
  const style = getComputedStyle(document.documentElement);
  return style.getPropertyValue(`--status-${status}`).trim() || style.getPropertyValue("--status-pending").trim();
}
const TARGET_WIDTH_PX = 1600;  // canvas pixels across the map: sharp on a tablet, light to redraw
const GOAL_RADIUS_M = 0.15, ITEM_RADIUS_M = 0.1, ROBOT_LENGTH_M = 0.9;
const FINGERTIP_PX = 22;  // how far (page pixels) a tap may land from an item's disc and still pick it

const NUMBER = /[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?/g;

/** The `resolution` and `origin` of a ROS map YAML (map_server's keys, as app/bim/maps.py writes them: the
 *  origin a block or flow list). */
export function mapGeometry(yaml) {
  const resolution = Number(/^resolution:\s*(\S+)/m.exec(yaml)?.[1]);
  const origin = /^origin:((?:.|\n(?![A-Za-z_]))*)/m.exec(yaml)?.[1].match(NUMBER)?.map(Number) ?? [];
  if (!(resolution > 0) || origin.length < 2) throw new Error("the map's YAML has no resolution or origin");
  return { resolution_m: resolution, origin_xy_m: origin.slice(0, 2) };
}

/** Half the horizontal field of view (radians), on the image's narrower side of the principal point. */
export function halfFovH(camera) {
  const [fx, , cx] = camera.K[0];
  return Math.atan(Math.min(cx, camera.width - cx) / fx);
}

export class StoreyMap {
  constructor(canvas) {
    this.canvas = canvas;
    this.image = null;
    this.goals = [];       // [{pose: [x, y, yaw], items: [guid]}]
    this.items = new Map();  // guid -> component (position [x, y, z])
    this.robots = new Map(); // robot id -> {x_m, y_m, yaw_rad}
    this.inspected = new Map();  // guid -> {component, status}: the items of the mission shown
    this.camera = null;
    this.shown = "";
  }

  /** Load the map of the storey `storeyGuid` (named `storey`) of model `modelId`, once, and redraw. */
  async show(modelId, storeyGuid, storey) {
    const key = `${modelId}/${storeyGuid}`;
    if (key === this.shown) return;
    const path = `/api/v1/bim/${modelId}/maps/${encodeURIComponent(storeyGuid)}`;
    const [yaml, png] = await Promise.all([get(`${path}?format=yaml`, "text"), get(`${path}?format=png`, "blob")]);
    this.geometry = mapGeometry(yaml);
    this.image = await createImageBitmap(png);
    this.shown = key;
    this.canvas.dataset.storey = storey;
    this.draw();
  }

  setPlan(goals, items, camera) {
    this.goals = goals;
    this.items = items;
    this.camera = camera;
    this.draw();
  }

  /** The items of a mission, each `{component, status}` by GUID, drawn filled in their status's colour. */
  setInspected(inspected) { this.inspected = inspected; this.draw(); }

  setRobotPose(robotId, pose) {
    if (pose?.x_m === undefined) return;
    this.robots.set(robotId, pose);
    this.draw();
  }

  /** The GUID of the inspected item drawn nearest the page point (clientX, clientY), within a fingertip of
   *  it; null when none is. */
  itemAt(clientX, clientY) {
    const box = this.canvas.getBoundingClientRect();
    if (!this.image || !box.width) return null;
    const across = box.width / this.canvas.width, down = box.height / this.canvas.height;  // page px per canvas px
    let nearest = null, within = FINGERTIP_PX;
    for (const [guid, [, u, v]] of Object.entries(this.statusPixels ?? {})) {
      const distance = Math.hypot(box.left + u * across - clientX, box.top + v * down - clientY);
      if (distance <= within) { nearest = guid; within = distance; }
    }
    return nearest;
  }

  /** Canvas pixel of building-frame point (x, y): the image's first row is the highest y. */
  toCanvas(x, y) {
    const { resolution_m, origin_xy_m } = this.geometry;
    return [((x - origin_xy_m[0]) / resolution_m) * this.scale,
            (this.image.height - (y - origin_xy_m[1]) / resolution_m) * this.scale];
  }

  metres(length_m) { return (length_m / this.geometry.resolution_m) * this.scale; }

  draw() {
    if (!this.image) return;
    const canvas = this.canvas, image = this.image;
    this.scale = Math.max(1, Math.min(8, Math.round(TARGET_WIDTH_PX / image.width)));
    canvas.width = image.width * this.scale;
    canvas.height = image.height * this.scale;
    const g = canvas.getContext("2d");
    g.imageSmoothingEnabled = false;
    g.drawImage(image, 0, 0, canvas.width, canvas.height);
    this.goals.forEach(goal => this.drawCone(g, goal));
    for (const item of this.items.values()) this.drawItem(g, item);
    const statusPixels = {};
    for (const [guid, { component, status }] of this.inspected) {
      const pixel = this.drawStatus(g, component, status);
      if (pixel) statusPixels[guid] = [status, ...pixel.map(Math.round)];
    }
    this.statusPixels = statusPixels;
    const goalPixels = this.goals.map((goal, index) => this.drawGoal(g, goal, index + 1));
    const robotPixels = [...this.robots.values()].map(pose => this.drawRobot(g, pose));
    const rounded = pixels => JSON.stringify(pixels.map(([u, v]) => [Math.round(u), Math.round(v)]));
    Object.assign(canvas.dataset, {  // what is drawn where, for tests and tools reading the page
      goals: String(this.goals.length), items: String(this.items.size), robots: String(this.robots.size),
      goalPixels: rounded(goalPixels), robotPixels: rounded(robotPixels), statusPixels: JSON.stringify(statusPixels),
    });
  }

  /** The camera's horizontal view from a goal: from the camera (forward_m ahead of the robot's centre) out to
   *  the farthest of the goal's items. */
  drawCone(g, goal) {
    if (!this.camera) return;
    const [x, y, yaw] = goal.pose;
    const forward_m = this.camera.forward_m ?? 0;
    const apex = [x + forward_m * Math.cos(yaw), y + forward_m * Math.sin(yaw)];
    const reach_m = Math.max(1, ...goal.items.map(guid => this.items.get(guid)?.position)
      .filter(Boolean).map(p => Math.hypot(p[0] - apex[0], p[1] - apex[1]) + 0.3));
    const half = halfFovH(this.camera);
    const [u, v] = this.toCanvas(...apex);
    g.fillStyle = COLOURS.cone;
    g.strokeStyle = COLOURS.goal;
    g.lineWidth = 1;
    g.beginPath();
    g.moveTo(u, v);
    g.arc(u, v, this.metres(reach_m), -(yaw + half), -(yaw - half));  // canvas angles turn clockwise
    g.closePath();
    g.fill();
    g.stroke();
  }

  drawGoal(g, goal, number) {
    const [x, y, yaw] = goal.pose;
    const [u, v] = this.toCanvas(x, y);
    const r = Math.max(6, this.metres(GOAL_RADIUS_M));
    g.fillStyle = COLOURS.goal;
    g.beginPath();
    g.arc(u, v, r, 0, 2 * Math.PI);
    g.fill();
    g.strokeStyle = COLOURS.goal;
    g.lineWidth = 3;
    g.beginPath();
    g.moveTo(u, v);
    g.lineTo(u + 2.2 * r * Math.cos(yaw), v - 2.2 * r * Math.sin(yaw));
    g.stroke();
    g.font = `bold ${Math.round(r * 1.6)}px system-ui, sans-serif`;
    g.fillText(String(number), u + r * 1.2, v - r * 1.2);
    return [u, v];
  }

  drawItem(g, item) {
    if (!item.position) return;
    const [u, v] = this.toCanvas(item.position[0], item.position[1]);
    g.strokeStyle = COLOURS.item;
    g.lineWidth = 3;
    g.beginPath();
    g.arc(u, v, Math.max(5, this.metres(ITEM_RADIUS_M)), 0, 2 * Math.PI);
    g.stroke();
  }

  drawStatus(g, component, status) {
    if (!component.position) return null;
    const [u, v] = this.toCanvas(component.position[0], component.position[1]);
    g.fillStyle = statusColour(status);
    g.beginPath();
    g.arc(u, v, Math.max(4, this.metres(ITEM_RADIUS_M) * 0.7), 0, 2 * Math.PI);
    g.fill();
    return [u, v];
  }

  drawRobot(g, pose) {
    const l = this.metres(ROBOT_LENGTH_M) / 2, yaw = pose.yaw_rad ?? 0;
    const [u, v] = this.toCanvas(pose.x_m, pose.y_m);
    const corner = (angle, length) => [u + length * Math.cos(yaw + angle), v - length * Math.sin(yaw + angle)];
    g.fillStyle = COLOURS.robot;
    g.beginPath();
    g.moveTo(...corner(0, l));
    g.lineTo(...corner(2.5, l));
    g.lineTo(...corner(-2.5, l));
    g.closePath();
    g.fill();
    return [u, v];
  }
}
