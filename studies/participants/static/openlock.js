// The OpenLock participant page: draws the room from the server's state and sends each
// movement to the server, which applies it to the room's finite-state machine and answers
// with the outcome. The page never decides what a movement does.
"use strict";

const KEY = "howwhy.openlock.participant";
const READ = "howwhy.openlock.instructions";
// Lever positions (x, y) in the room's units, indexed 0 UPPERRIGHT .. 6 LOWERRIGHT as in
// howwhy.sims.openlock.rooms.LEVER_POSES; the door stands at (15, 0), 10 long.
const LEVERS = [[11, 11], [0, 15], [-11, 11], [-15, 0], [-11, -11], [0, -15], [11, -11]];
const SCALE = 10, CENTRE = 200, SVG = "http://www.w3.org/2000/svg";
const RESET_MS = 700;

let participant = null, state = null, busy = false;

const $ = (id) => document.getElementById(id);
const px = (x, y) => [CENTRE + x * SCALE, CENTRE - y * SCALE];

function element(name, attributes, parent) {
  const node = document.createElementNS(SVG, name);
  for (const [key, value] of Object.entries(attributes)) node.setAttribute(key, value);
  if (parent) parent.appendChild(node);
  return node;
}

function message(text, warn) {
  $("message").textContent = text || "";
  $("message").className = warn ? "warn" : "";
}

// obs: 7 pushed bits, 7 active bits, door unlocked, door open (howwhy.sims.openlock.core)
function draw(obs) {
  const svg = $("room");
  svg.replaceChildren();
  element("circle", { cx: CENTRE, cy: CENTRE, r: 185, fill: "#fafafa", stroke: "#bbb" }, svg);
  LEVERS.forEach(([x, y], i) => {
    const length = Math.hypot(x, y), ux = x / length, uy = y / length;
    const pushed = obs[i] === 1, active = obs[7 + i] === 1;
    const inner = length - 3.5, outer = length + 3.5;
    const knob = pushed ? inner + 0.8 : outer - 0.8;
    const group = element("g", {
      class: "lever", "data-lever": i, "data-pushed": pushed ? 1 : 0,
      "data-active": active ? 1 : 0, tabindex: 0, role: "button",
      "aria-label": `lever ${i + 1}, ${pushed ? "pushed" : "pulled"}`,
    }, svg);
    const [x1, y1] = px(ux * inner, uy * inner), [x2, y2] = px(ux * outer, uy * outer);
    element("line", { x1, y1, x2, y2, stroke: "#444", "stroke-width": 6,
                      "stroke-linecap": "round" }, group);
    const [kx, ky] = px(ux * knob, uy * knob);
    element("circle", { class: "knob", cx: kx, cy: ky, r: 15,
                        fill: active ? "#9a9a9a" : "#f2f2f2", stroke: "#333",
                        "stroke-width": 1.5 }, group);
    const [hx, hy] = px(ux * length, uy * length);
    element("circle", { cx: hx, cy: hy, r: 42, fill: "transparent" }, group);
    listen(group, i, ux, uy);
  });
  const unlocked = obs[14] === 1, open = obs[15] === 1;
  const [hingeX, hingeY] = px(15, -5);
  const [endX, endY] = open ? px(21, 1) : px(15, 5);
  element("line", { id: "door", x1: hingeX, y1: hingeY, x2: endX, y2: endY, stroke: "#7a4a1e",
                    "stroke-width": 10, "data-open": open ? 1 : 0,
                    "data-unlocked": unlocked ? 1 : 0 }, svg);
  if (!unlocked) {
    const [lx, ly] = px(17.5, 3.8);
    element("circle", { id: "lock", cx: lx, cy: ly, r: 9, fill: "#111" }, svg);
  }
}

// A click toggles a lever (push when pulled, pull when pushed); a drag towards the centre
// pushes it and away from the centre pulls it.
function listen(group, i, ux, uy) {
  let start = null;
  group.addEventListener("pointerdown", (event) => { start = [event.clientX, event.clientY]; });
  group.addEventListener("pointerup", (event) => {
    if (start === null) return;
    const along = (event.clientX - start[0]) * ux - (event.clientY - start[1]) * uy;
    start = null;
    const pushed = group.getAttribute("data-pushed") === "1";
    let push = !pushed;
    if (Math.abs(along) > 12) push = along < 0;
    send(push ? i : 7 + i);
  });
  group.addEventListener("keydown", (event) => {
    if (event.key === "Enter" || event.key === " ") {
      event.preventDefault();
      send(group.getAttribute("data-pushed") === "1" ? 7 + i : i);
    }
  });
}

function counters(s) {
  $("room-number").textContent = Math.min(s.room_index + 1, s.rooms.length);
  $("room-count").textContent = s.rooms.length;
  $("attempt").textContent = s.attempt;
  $("attempts-left").textContent = s.attempts_left;
  $("moves-left").textContent = 3 - s.actions_in_attempt;
  $("found").textContent = s.solutions_found;
  $("solutions").textContent = s.num_solutions;
}

function render(s) {
  state = s;
  if (s.finished) { finish(); return; }
  show("play");
  counters(s);
  draw(s.obs);
  document.body.dataset.seq = s.seq;
  document.body.dataset.ready = "1";
}

function finish() {
  $("code").textContent = participant;
  show("debrief");
}

async function resync(text) {
  const reply = await api("GET", `/api/openlock/participants/${participant}`);
  if (reply.ok) render(reply.data);
  message(text, true);
}

async function send(action) {
  if (busy || state === null || state.finished) return;
  busy = true;
  document.body.dataset.ready = "0";
  try {
    const reply = await api("POST", `/api/openlock/participants/${participant}/actions`,
                            { action, seq: state.seq });
    if (!reply.ok) {
      await resync(reply.status === 409 ? "That movement was already counted." : reply.data.error);
      return;
    }
    const outcome = reply.data;
    if (!outcome.room_finished) counters(outcome.state);
    draw(outcome.obs);
    if (outcome.new_solution) message("You found a new combination!");
    else if (outcome.attempt_finished) message("The attempt is over; the room resets.");
    else message("");
    if (outcome.room_finished) {
      const found = outcome.solutions_found;
      $("between-text").textContent = outcome.finished
        ? "" : `You found ${found} combination${found === 1 ? "" : "s"}. A new room is next: ` +
          "its levers may be in other places.";
      state = outcome.state;
      await pause(RESET_MS);
      if (outcome.finished) finish(); else show("between");
      return;
    }
    if (outcome.attempt_finished) await pause(RESET_MS);
    render(outcome.state);
  } catch (error) {
    await resync("The server did not answer; your last movement may not have counted.");
  } finally {
    busy = false;
    document.body.dataset.ready = "1";
  }
}

const pause = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

async function start() {
  participant = remembered(KEY);
  if (participant) {
    const reply = await api("GET", `/api/openlock/participants/${participant}`);
    if (reply.ok) {
      if (reply.data.seq === 0 && !remembered(READ)) { state = reply.data; show("instructions"); }
      else render(reply.data);
      return;
    }
    remember(KEY, null);
    participant = null;
  }
  show("consent");
}

onConsent("/api/openlock/participants", KEY, (data) => {
  participant = data.participant;
  state = data.state;
  show("instructions");
});
$("begin").addEventListener("click", () => { remember(READ, "1"); render(state); });
$("push-door").addEventListener("click", () => send(14));
$("next-room").addEventListener("click", () => { message(""); render(state); });

start();
