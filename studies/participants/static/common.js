// Shared by the study pages: JSON requests that report errors, and screen switching.
"use strict";

async function api(method, path, body) {
  const options = { method, headers: {} };
  if (body !== undefined) {
    options.headers["content-type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  const response = await fetch(path, options);
  let data = null;
  try { data = await response.json(); } catch (error) { data = { error: response.statusText }; }
  return { status: response.status, ok: response.ok, data };
}

function show(id) {
  for (const screen of document.querySelectorAll(".screen")) screen.hidden = screen.id !== id;
}

function remembered(key) { try { return localStorage.getItem(key); } catch (e) { return null; } }
function remember(key, value) {
  try { value === null ? localStorage.removeItem(key) : localStorage.setItem(key, value); }
  catch (e) { /* private mode: a reload starts again */ }
}
