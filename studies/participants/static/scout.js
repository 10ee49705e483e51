// The scout game's participant page: draws the round the server sends (the map as the scouts
// have seen it, their proposals and the format's explanations) and sends back the commander's
// accept/reject, rating and answer. The scouts' reasoning (algorithm 1) runs on the server;
// this page only shows and collects.
"use strict";

const KEY = "howwhy.scout.participant";
const SVG = "http://www.w3.org/2000/svg";
const FLUENTS = ["time", "devices", "explored", "resources"];
const PLANS = {  // the server's sub-goal names, in the commander's words
  destination: "head for the destination", device: "investigate a device",
  explore: "explore the frontier", resource: "collect a resource",
};
const PREDICTIONS = [  // the behaviour question's answers (the server's names)
  ["destination", "head for the destination"], ["device", "investigate a device"],
  ["frontier", "explore the frontier"], ["resource", "collect a resource"],
];
const TILE = { unknown: "#9e9e9e", free: "#f4f1e8", obstacle: "#5b4636" };
const TARGET = "#b34700";  // the dashed squares where the scouts propose to go

let participant = null, info = null, view = null, busy = false;
let decisions = [], rating = null, predictions = [], values = [25, 25, 25, 25];
let locked = [false, false, false, false], survey = {};

const $ = (id) => document.getElementById(id);

function element(name, attributes, parent) {
  const node = document.createElementNS(SVG, name);
  for (const [key, value] of Object.entries(attributes)) node.setAttribute(key, value);
  if (parent) parent.appendChild(node);
  return node;
}

function html(tag, attributes, text, parent) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attributes || {})) node.setAttribute(key, value);
  if (text !== undefined && text !== null) node.textContent = text;
  if (parent) parent.appendChild(node);
  return node;
}

function message(text, warn) {
  $("message").textContent = text || "";
  $("message").className = warn ? "warn" : "";
}

// rows of [name, fraction, words]: the words (default the percentage) beside the bar
function bars(target, entries) {
  target.replaceChildren();
  for (const [name, fraction, words] of entries) {
    const row = html("div", { class: "bar", "data-name": name }, null, target);
    html("span", {}, name, row);
    const track = html("span", { class: "track" }, null, row);
    // CSSOM, not a style attribute: the content security policy refuses inline styles
    html("span", { class: "fill" }, null, track).style.width = `${Math.round(100 * fraction)}%`;
    html(words ? "small" : "b", {}, words || `${Math.round(100 * fraction)}%`, row);
  }
}

// --- the map, as the scouts have seen it (tiles: -1 unknown, 0 free, 1 obstacle, 2 device,
// 3 resource; positions [row, col])
function drawMap(map, proposals) {
  const svg = $("map"), size = map.size, cell = 400 / size;
  svg.replaceChildren();
  const key = (cells) => new Set(cells.map(([r, c]) => `${r},${c}`));
  const investigated = key(map.investigated), collected = key(map.collected);
  const legend = map.legend;
  map.tiles.forEach((row, r) => row.forEach((tile, c) => {
    const x = c * cell, y = r * cell;
    const kind = tile === legend.unknown ? "unknown" : tile === legend.obstacle ? "obstacle"
      : tile === legend.device ? "device" : tile === legend.resource ? "resource" : "free";
    const fill = TILE[kind] || TILE.free;
    element("rect", { x, y, width: cell, height: cell, fill, stroke: "#ddd",
                      "stroke-width": 0.5, "data-tile": kind, "data-row": r,
                      "data-col": c }, svg);
    const cx = x + cell / 2, cy = y + cell / 2;
    if (kind === "device") {
      const done = investigated.has(`${r},${c}`);
      element("polygon", {
        points: `${cx},${cy - 7} ${cx + 7},${cy} ${cx},${cy + 7} ${cx - 7},${cy}`,
        fill: done ? "#f2b8b8" : "#c62828", stroke: "#7f0000", class: "device",
        "data-investigated": done ? 1 : 0 }, svg);
    } else if (kind === "resource") {
      const done = collected.has(`${r},${c}`);
      element("circle", { cx, cy, r: 6, fill: done ? "#c8e6c9" : "#2e7d32",
                          stroke: "#1b5e20", class: "resource",
                          "data-collected": done ? 1 : 0 }, svg);
    }
  }));
  const mark = ([r, c], text, fill, id) => {
    element("rect", { x: c * cell + 1, y: r * cell + 1, width: cell - 2, height: cell - 2,
                      fill: "none", stroke: fill, "stroke-width": 3, id }, svg);
    const label = element("text", { x: c * cell + cell / 2, y: r * cell + cell / 2 + 4,
                                    "text-anchor": "middle", "font-size": 11,
                                    "font-weight": 700, fill }, svg);
    label.textContent = text;
  };
  // each proposal's target square, marked with its scout's number (the explanations name it);
  // scouts heading for the same square share one label ("2,3")
  const labels = new Map();
  for (const proposal of proposals) {
    if (!proposal.target) continue;
    const [r, c] = proposal.target;
    element("rect", { x: c * cell + 1.5, y: r * cell + 1.5, width: cell - 3, height: cell - 3,
                      fill: "none", stroke: TARGET, "stroke-width": 2.5,
                      "stroke-dasharray": "4 2", class: "target",
                      "data-scout": proposal.scout }, svg);
    const key = `${r},${c}`;
    labels.set(key, [...(labels.get(key) || []), proposal.scout]);
  }
  mark(map.base, "B", "#1f4e99", "base");
  mark(map.destination, "D", "#b8860b", "destination");
  map.scouts.forEach(([r, c], i) => {
    const g = element("g", { class: "scout", "data-scout": i + 1 }, svg);
    element("circle", { cx: c * cell + cell / 2, cy: r * cell + cell / 2, r: cell / 2 - 1,
                        fill: "#1565c0", stroke: "#fff", "stroke-width": 1.5 }, g);
    const label = element("text", { x: c * cell + cell / 2, y: r * cell + cell / 2 + 4,
                                    "text-anchor": "middle", "font-size": 11, fill: "#fff",
                                    "font-weight": 700 }, g);
    label.textContent = i + 1;
  });
  // the target labels last, so that no scout covers them
  for (const [key, scouts] of labels) {
    const [r, c] = key.split(",").map(Number);
    // above the square (below it on the top row), clear of the device or resource drawn in it
    const y = r > 0 ? r * cell - 2 : (r + 1) * cell + 9;
    const label = element("text", { x: c * cell + cell / 2, y, "text-anchor": "middle",
                                    "font-size": 10, "font-weight": 700, fill: TARGET,
                                    stroke: "#fff", "stroke-width": 2.5,
                                    "paint-order": "stroke", class: "target-label" }, svg);
    label.textContent = scouts.join(",");
  }
}

function drawLegend() {
  const list = $("legend");
  list.replaceChildren();
  const entries = [
    ["not seen yet", (s) => element("rect", { width: 16, height: 16, fill: TILE.unknown }, s)],
    ["open ground", (s) => element("rect", { width: 16, height: 16, fill: TILE.free,
                                              stroke: "#ccc" }, s)],
    ["obstacle", (s) => element("rect", { width: 16, height: 16, fill: TILE.obstacle }, s)],
    ["device (pale: investigated)", (s) => element("polygon", {
      points: "8,1 15,8 8,15 1,8", fill: "#c62828" }, s)],
    ["resource (pale: collected)", (s) => element("circle", { cx: 8, cy: 8, r: 6,
                                                              fill: "#2e7d32" }, s)],
    ["scout", (s) => element("circle", { cx: 8, cy: 8, r: 7, fill: "#1565c0" }, s)],
    ["B base, D destination", (s) => element("rect", { x: 1, y: 1, width: 14, height: 14,
                                                        fill: "none", stroke: "#1f4e99",
                                                        "stroke-width": 2 }, s)],
    ["square n: where scout n proposes to go", (s) => element("rect", {
      x: 1.5, y: 1.5, width: 13, height: 13, fill: "none", stroke: TARGET, "stroke-width": 2,
      "stroke-dasharray": "4 2" }, s)],
  ];
  for (const [text, draw] of entries) {
    const item = html("li", {}, null, list);
    const icon = element("svg", { viewBox: "0 0 16 16" }, item);
    draw(icon);
    html("span", {}, text, item);
  }
}

// --- the orders panel: proposals, rating, question
function pressed(group, chosen) {
  for (const button of group.querySelectorAll("button")) {
    button.setAttribute("aria-pressed", button === chosen ? "true" : "false");
  }
}

function drawProposals() {
  const target = $("proposals");
  target.replaceChildren();
  decisions = view.proposals.map(() => null);
  if (view.proposals.length === 0) {
    html("p", { id: "no-proposal" },
         "The scouts propose nothing this round: they move as they think best.", target);
  }
  view.proposals.forEach((proposal, i) => {
    const card = html("div", { class: "proposal", "data-scout": proposal.scout }, null, target);
    html("div", { class: "plan" },
         `Scout ${proposal.scout} proposes to ${PLANS[proposal.plan] || proposal.plan}`, card);
    if (proposal.explanation) html("p", { class: "explanation" }, proposal.explanation, card);
    const decide = html("div", { class: "decide" }, null, card);
    for (const [label, value] of [["Accept", true], ["Reject", false]]) {
      const button = html("button", { class: value ? "accept" : "reject",
                                      "data-accept": value ? 1 : 0, "aria-pressed": "false" },
                          label, decide);
      button.addEventListener("click", () => {
        decisions[i] = value;
        pressed(decide, button);
        ready();
      });
    }
  });
}

function drawRating() {
  rating = null;
  const asked = view.ask.includes("rating");
  $("rating").hidden = !asked;
  const choices = $("rating-choices");
  choices.replaceChildren();
  if (!asked) return;
  for (let score = 1; score <= 5; score++) {
    const button = html("button", { "data-rating": score, "aria-pressed": "false" },
                        String(score), choices);
    button.addEventListener("click", () => { rating = score; pressed(choices, button); ready(); });
  }
}

// value sliders: whole percentages always summing to 100; moving one rescales the unlocked
// others in proportion (fig. 4.5a), a locked one keeps its value
function rebalance(changed, wanted) {
  const free = values.map((_, i) => i).filter((i) => i !== changed && !locked[i]);
  const fixed = values.reduce((sum, v, i) => (i !== changed && locked[i] ? sum + v : sum), 0);
  if (free.length === 0) return;  // everything else locked: nothing can give way
  const target = Math.max(0, Math.min(wanted, 100 - fixed));
  const rest = 100 - fixed - target;
  const before = free.reduce((sum, i) => sum + values[i], 0);
  const shares = free.map((i) => (before > 0 ? values[i] / before : 1 / free.length) * rest);
  const floors = shares.map(Math.floor);
  let left = rest - floors.reduce((a, b) => a + b, 0);
  const order = shares.map((s, k) => [s - floors[k], k]).sort((a, b) => b[0] - a[0]);
  for (const [, k] of order) { if (left <= 0) break; floors[k] += 1; left -= 1; }
  values[changed] = target;
  free.forEach((i, k) => { values[i] = floors[k]; });
}

function drawSliders() {
  const target = $("sliders");
  target.replaceChildren();
  FLUENTS.forEach((name, i) => {
    const row = html("div", { class: "slider" }, null, target);
    html("span", {}, name, row);
    const input = html("input", { type: "range", min: 0, max: 100, step: 1, value: values[i],
                                  "data-fluent": name, "aria-label": `${name} percent` },
                       null, row);
    html("b", { "data-shown": name }, `${values[i]}%`, row);
    const label = html("label", {}, null, row);
    const lock = html("input", { type: "checkbox", "data-lock": name,
                                 "aria-label": `lock ${name}` }, null, label);
    lock.checked = locked[i];
    label.append(" lock");
    input.addEventListener("input", () => {
      rebalance(i, Number(input.value));
      syncSliders();
    });
    lock.addEventListener("change", () => { locked[i] = lock.checked; });
  });
}

function syncSliders() {
  FLUENTS.forEach((name, i) => {
    document.querySelector(`[data-fluent="${name}"]`).value = values[i];
    document.querySelector(`[data-shown="${name}"]`).textContent = `${values[i]}%`;
  });
}

function drawPredictions() {
  const target = $("predictions");
  target.replaceChildren();
  predictions = view.map.scouts.map(() => null);
  view.map.scouts.forEach((_, i) => {
    const row = html("div", { class: "prediction" }, null, target);
    html("span", {}, `Scout ${i + 1}`, row);
    const select = html("select", { "data-predict": i + 1,
                                    "aria-label": `scout ${i + 1}'s next sub-goal` },
                        null, row);
    html("option", { value: "" }, "choose…", select);
    for (const [value, text] of PREDICTIONS) html("option", { value }, text, select);
    select.addEventListener("change", () => { predictions[i] = select.value || null; ready(); });
  });
}

function answer() {
  if (view.ask.includes("value")) return values.map((v) => v / 100);
  if (view.ask.includes("behavior")) return predictions.slice();
  return null;
}

function ready() {
  const complete = decisions.every((d) => d !== null)
    && (!view.ask.includes("rating") || rating !== null)
    && (!view.ask.includes("behavior") || predictions.every((p) => p !== null));
  $("send-round").disabled = busy || !complete;
  return complete;
}

function render(next) {
  view = next;
  document.body.dataset.round = view.round;
  document.body.dataset.finished = view.finished ? "1" : "0";
  if (view.finished) { renderEnd(); return; }
  show("play");
  $("round-number").textContent = view.round;
  $("round-limit").textContent = view.max_rounds;
  focusHeading("play");  // each round starts at its heading, read out with its number
  markShown();
  // the status words come from the server (what has happened so far)
  $("score").textContent = view.panel.score;
  bars($("theta"), FLUENTS.map((f, i) => [f, info.theta_star[i]]));
  bars($("fluents"), view.panel.fluents.map((row) => [row.fluent, row.fraction, row.text]));
  $("last-moves").textContent = view.panel.moves;
  drawMap(view.map, view.proposals);
  drawProposals();
  drawRating();
  $("question-value").hidden = !view.ask.includes("value");
  $("question-behavior").hidden = !view.ask.includes("behavior");
  if (view.ask.includes("value")) drawSliders();
  if (view.ask.includes("behavior")) drawPredictions();
  message("");
  busy = false;
  ready();
  document.body.dataset.ready = "1";
}

function renderEnd() {
  const score = view.score.total.toFixed(1);
  $("final-score").textContent = score;
  $("debrief-score").textContent = score;
  if (view.survey && view.survey.answered) {
    $("code").textContent = participant;
    show("debrief");
    showCompletion(view.completion);
    document.body.dataset.ready = "1";
    return;
  }
  show("survey");
  const target = $("survey-items");
  target.replaceChildren();
  survey = {};
  const [low, high] = view.survey.scale;
  for (const [key, text] of Object.entries(view.survey.items)) {
    const item = html("fieldset", { class: "item", "data-item": key }, null, target);
    html("legend", {}, text, item);
    const scale = html("div", { class: "scale" }, null, item);
    for (let value = low; value <= high; value++) {
      const label = html("label", {}, null, scale);
      const input = html("input", { type: "radio", name: key, value }, null, label);
      label.append(` ${value}`);
      input.addEventListener("change", () => {
        survey[key] = value;
        $("send-survey").disabled = Object.keys(survey).length !== Object.keys(view.survey.items).length;
      });
    }
  }
  $("send-survey").disabled = true;
  document.body.dataset.ready = "1";
}

async function sendRound() {
  if (busy || !ready()) return;
  busy = true;
  document.body.dataset.ready = "0";
  $("send-round").disabled = true;
  message("The scouts are moving…");
  const body = {
    round: view.round,
    accept: view.proposals.length ? decisions.slice() : null,
    rating: view.ask.includes("rating") ? rating : null,
    answer: answer(),
    client: clock(),
  };
  let reply;
  try {
    reply = await api("POST", `api/scout/participants/${participant}/round`, body);
  } catch (error) {  // the connection failed: the same round can be sent again
    busy = false;
    message("The server could not be reached: press Send again in a moment.", true);
    ready();
    document.body.dataset.ready = "1";
    return;
  }
  if (reply.ok) { render(reply.data); return; }
  // refused (a round sent twice from two tabs, say): show the round the server is waiting for
  const again = await api("GET", `api/scout/participants/${participant}/round`);
  busy = false;
  if (again.ok && again.data.round !== view.round) { render(again.data); return; }
  message(`Not sent: ${reply.data.error}`, true);
  ready();
  document.body.dataset.ready = "1";
}

async function sendSurvey() {
  $("send-survey").disabled = true;
  document.body.dataset.ready = "0";
  const reply = await api("POST", `api/scout/participants/${participant}/survey`,
                          { answers: survey, client: clock() });
  if (reply.ok) { render(reply.data); return; }
  $("survey-error").textContent = `Not sent: ${reply.data.error}`;
  $("send-survey").disabled = false;
  document.body.dataset.ready = "1";
}

// the familiarisation questions (section 4.3.2): a participant who misses one is removed
function familiarisation() {
  show("familiarisation");
  const target = $("familiarisation-items");
  target.replaceChildren();
  const chosen = {}, questions = info.familiarisation.questions;
  for (const [key, question] of Object.entries(questions)) {
    const item = html("fieldset", { class: "item", "data-question": key }, null, target);
    html("legend", {}, question.question, item);
    const scale = html("div", { class: "scale" }, null, item);
    for (const [value, text] of Object.entries(question.choices)) {
      const label = html("label", {}, null, scale);
      const input = html("input", { type: "radio", name: `f-${key}`, value }, null, label);
      label.append(` ${text}`);
      input.addEventListener("change", () => {
        chosen[key] = value;
        $("send-familiarisation").disabled =
          Object.keys(chosen).length !== Object.keys(questions).length;
      });
    }
  }
  $("send-familiarisation").disabled = true;
  $("send-familiarisation").onclick = async () => {
    $("send-familiarisation").disabled = true;
    const reply = await api("POST", `api/scout/participants/${participant}/familiarisation`,
                            { answers: chosen, client: clock() });
    if (!reply.ok) {
      $("familiarisation-error").textContent = `Not sent: ${reply.data.error}`;
      $("send-familiarisation").disabled = false;
      return;
    }
    if (reply.data.excluded) excluded();
    else await begin();
  };
  document.body.dataset.ready = "1";
}

function excluded() {
  $("excluded-code").textContent = participant;
  show("excluded");
  document.body.dataset.ready = "1";
}

function instructions() {
  for (const item of document.querySelectorAll("#instructions [data-for]")) {
    const wanted = item.dataset.for;
    item.hidden = !(wanted === info.question || (wanted === "explanation" && info.format !== "proposal"));
  }
  $("rounds-limit").textContent = info.max_rounds;
  show("instructions");
}

async function begin() {
  const reply = await api("GET", `api/scout/participants/${participant}/round`);
  if (reply.ok) render(reply.data);
}

async function load() {
  const reply = await api("GET", `api/scout/participants/${participant}`);
  if (!reply.ok) return false;
  info = reply.data;
  document.body.dataset.format = info.format;
  document.body.dataset.question = info.question;
  if (info.excluded) excluded();
  else if (info.familiarisation.answered) await begin();  // a reload goes back to the game
  else instructions();
  return true;
}

async function start() {
  drawLegend();
  participant = remembered(KEY);
  if (participant && await load()) return;
  remember(KEY, null);
  participant = null;
  show("consent");
}

loadTexts("scout");
onConsent("api/scout/participants", KEY, async (data) => {
  participant = data.participant;
  await load();
});
$("begin").addEventListener("click", familiarisation);
$("send-round").addEventListener("click", sendRound);
$("send-survey").addEventListener("click", sendSurvey);

start();
