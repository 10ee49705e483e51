// The trust survey page: every answer goes to the server, which keeps the protocol's order
// (videos, rating, predictions, check) and answers with the participant's state.
"use strict";

const KEY = "howwhy.trust.participant";
let participant = null, state = null, videoIndex = 0;
const $ = (id) => document.getElementById(id);

function render(s) {
  state = s;
  document.body.dataset.phase = s.phase;
  // a reload resumes at the first video not yet played to its end
  if (s.phase === "familiarisation") showVideo(watchedFamiliarisation(s));
  else if (s.phase === "prediction") showQuestion();
  else if (s.phase === "check") showCheck();
  else { $("code").textContent = participant; show("debrief"); showCompletion(s.completion); }
}

function watchedFamiliarisation(s) {
  let index = 0;
  while (index < s.video_names.length && s.watched.includes(s.video_names[index])) index += 1;
  return Math.max(index, videoIndex);
}

// A video plays once through without controls (no seeking); the server is told when it
// begins, and refuses the answers that depend on it until its length has passed. It counts as
// watched when it has played to its end; where autoplay is refused, a button starts it.
function play(video, src, name, button, onEnded) {
  let told = false;
  video.onplaying = () => {
    button.hidden = true;
    if (told) return;
    told = true;
    api("POST", `api/trust/participants/${participant}/videos`, { video: name, client: clock() });
  };
  video.onended = onEnded;
  video.src = src.replace(/^\//, "");  // relative: the app may sit under a sub-path
  video.load();
  button.onclick = () => video.play();
  video.play().catch(() => { button.hidden = false; });
}

function showVideo(index) {
  videoIndex = index;
  if (index >= state.videos.length) { show("rating"); return; }
  show("familiarisation");
  $("video-number").textContent = index + 1;
  focusHeading("familiarisation");  // the second video replaces the first on the same screen
  $("video-next").disabled = true;
  play($("video"), state.videos[index], state.video_names[index], $("video-play"),
    () => { $("video-next").disabled = false; });
}

function showQuestion() {
  show("prediction");
  const position = state.questions.findIndex((q) => q.question === state.next_question);
  const question = state.questions[position];
  $("question-number").textContent = position + 1;
  $("question-count").textContent = state.questions.length;
  focusHeading("prediction");
  const choices = $("choices");
  choices.replaceChildren();
  for (const choice of state.choices) {
    const button = document.createElement("button");
    button.textContent = choice;
    button.dataset.choice = choice;
    button.disabled = true;
    button.addEventListener("click", () => send("answers",
      { question: question.question, chosen_action: choice }));
    choices.appendChild(button);
  }
  play($("clip"), question.clip, question.video, $("clip-play"), () => {
    for (const button of choices.children) button.disabled = false;
  });
}

function showCheck() {
  show("check");
  $("check-question").textContent = state.check.question;
  const choices = $("check-choices");
  choices.replaceChildren();
  for (const [key, text] of Object.entries(state.check.choices)) {
    const button = document.createElement("button");
    button.textContent = text;
    button.dataset.answer = key;
    button.addEventListener("click", () => send("check", { answer: key }));
    choices.appendChild(button);
  }
}

async function send(what, body) {
  for (const button of document.querySelectorAll("section:not([hidden]) button")) {
    button.disabled = true;
  }
  const reply = await api("POST", `api/trust/participants/${participant}/${what}`,
                          { ...body, client: clock() });
  if (reply.ok) { render(reply.data); return; }
  const again = await api("GET", `api/trust/participants/${participant}`);
  if (again.ok) render(again.data);
}

async function start() {
  participant = remembered(KEY);
  if (participant) {
    const reply = await api("GET", `api/trust/participants/${participant}`);
    if (reply.ok) { render(reply.data); return; }
    remember(KEY, null);
    participant = null;
  }
  show("consent");
}

loadTexts("trust");
onConsent("api/trust/participants", KEY, (data) => {
  participant = data.participant;
  render(data.state);
});
$("video-next").addEventListener("click", () => showVideo(videoIndex + 1));
// the slider starts with no answer: Next waits for it to be moved, so its starting position
// is never sent as one
$("rating-value").addEventListener("input", () => {
  const slider = $("rating-value");
  $("rating-shown").textContent = slider.value;
  slider.setAttribute("aria-valuetext", slider.value);
  $("rating-send").disabled = false;
});
$("rating-send").addEventListener("click", () =>
  send("trust", { rating: Number($("rating-value").value) }));

start();
