// What a stored building plan builds, read from its text as the page gets it (GET /api/v1/plans/{id}/text): pure
// functions, no DOM, so that node can check them against the achiever's own reading (tests/test_dashboard_files.py).

const BUILDING = "building";  // the plan's building frame (app/assembly/achiever.py BUILDING_FRAME)

/**
 * What a stored plan builds (docs/plan-format.md): its instructions in step order (comments and blank lines
 * are no steps) and, per block, the step that places it: the gripper opening after it closed at a frame other
 * than the building's, as app/assembly/achiever.py placed_blocks says. A block is named by the comment the
 * plan generator writes before its steps (``# c0b0 from block100``), else by the frame it was picked at.
 */
export function planBlocks(text) {
  const steps = [], blocks = [];
  let named = null, at = null, held = null;
  text.split("\n").forEach((raw, index) => {
    const [code, comment = ""] = raw.split(/#(.*)/s);
    const words = code.trim().split(/\s+/);
    const name = /^\s*(\S+) from \S+/.exec(comment)?.[1];
    if (!code.trim()) { if (name) named = name; return; }
    const step = steps.length;
    steps.push({ line: index + 1, text: code.trim() });
    if (words[0] === "Goto") at = words[1];
    else if (words[0] === "Gripper" && Number(words[1]) === 1) held = at !== BUILDING ? at : null;
    else if (words[0] === "Gripper" && held !== null) {
      blocks.push({ name: named ?? held, frame: held, placedAtStep: step });
      held = null;
      named = null;
    }
  });
  return { steps, blocks };
}

/** Each design block's state after ``lastCompletedStep``: placed once its release completed, else colliding
 *  when the layout found it in a collision, else planned. */
export function blockStates(design, blocks, lastCompletedStep) {
  const placedAt = new Map(blocks.map(b => [b.name, b.placedAtStep]));
  const colliding = new Set(design.collisions.flatMap(c => [c.a, c.b]));
  return new Map(design.blocks.map(b => {
    const step = placedAt.get(b.name);
    const state = step !== undefined && step <= lastCompletedStep ? "placed" : colliding.has(b.name) ? "colliding" : "planned";
    return [b.name, state];
  }));
}
