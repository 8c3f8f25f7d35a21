// Landing page: the scenes (with their pictures) and the live sessions, from the JSON API.
"use strict";

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  for (const c of children) e.append(c);
  return e;
}

async function getJSON(url) {
  const r = await fetch(url, { headers: { Accept: "application/json" } });
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return r.json();
}

async function showScenes() {
  const box = document.getElementById("scene-list");
  try {
    const scenes = await getJSON("api/scenes");
    box.replaceChildren(...scenes.map((s) => {
      if (!s.available) {
        return el("article", { class: "card unavailable" },
          el("h3", {}, `${s.title} (unavailable)`),
          el("p", {}, s.description),
          el("p", { class: "error" }, (s.problem || "").split("\n")[0]),
          s.install ? el("p", {}, "To make it available: ", el("code", {}, s.install)) : "",
          el("p", {}, el("code", {}, s.id)));
      }
      const constraints = s.constraints.map((c) => c.id).join(", ");
      return el("article", { class: "card" },
        el("a", { href: s.demo_url, title: `Open ${s.title}` },
          el("img", { src: s.picture_url, alt: `Drawing of ${s.title}`, width: 360, height: 240 })),
        el("h3", {}, s.title),
        el("p", {}, s.description),
        el("p", { class: "muted" },
          `Robots: ${s.robots.map((r) => r.name).join(", ")}. Constraints: ${constraints || "none"}.`),
        el("p", {}, el("a", { class: "button", href: s.demo_url }, "Open a session"),
          " ", el("code", {}, s.id)));
    }));
  } catch (err) {
    box.replaceChildren(el("p", { class: "error" }, `Could not load the scenes: ${err.message}`));
  }
}

async function showSessions() {
  const box = document.getElementById("session-list");
  try {
    const sessions = await getJSON("api/sessions");
    if (!sessions.length) {
      box.replaceChildren(el("p", { class: "muted" }, "No live sessions."));
      return;
    }
    const rows = sessions.map((s) => el("tr", {},
      el("td", {}, el("code", {}, s.id)),
      el("td", {}, s.title),
      el("td", {}, s.realtime ? "real time" : "stepped"),
      el("td", {}, s.realtime ? el("a", { href: s.watch_url }, "watch") : el("a", { href: s.state_url }, "state")),
      el("td", {}, el("a", { href: s.share_url }, "open a copy"))));
    box.replaceChildren(el("table", {},
      el("thead", {}, el("tr", {}, ...["id", "scene", "mode", "view", "share"].map((h) => el("th", {}, h)))),
      el("tbody", {}, ...rows)));
  } catch (err) {
    box.replaceChildren(el("p", { class: "error" }, `Could not load the sessions: ${err.message}`));
  }
}

// How many realtime sessions run and fit (GET api/capacity): the server refuses a realtime
// session past that (503), and a stepped one (realtime: false) is still possible.
function capacityText(c) {
  const running = `${c.realtime} realtime session${c.realtime === 1 ? "" : "s"} running`;
  if (c.admits_realtime) return `${running}; this server holds ${c.fits} on time.`;
  if (!c.admits_stepped) {
    return `${running}; no room for another session (${c.sessions} of ${c.max_sessions} live). ` +
      "Close one (DELETE api/sessions/ID) to open another.";
  }
  return `${running}, as many as this server holds on time (${c.fits}): a new realtime session is ` +
    'refused. A non-realtime (stepped) session is still possible: POST api/sessions with "realtime": false.';
}

async function showCapacity() {
  const box = document.getElementById("capacity");
  try {
    const c = await getJSON("api/capacity");
    box.textContent = capacityText(c);
    box.className = c.admits_realtime ? "muted" : "error";
    for (const a of document.querySelectorAll('a[href*="demo/"]')) {
      a.classList.toggle("full", !c.admits_realtime);
      if (c.admits_realtime) a.removeAttribute("title");
      else a.title = "the server holds no more realtime sessions now";
    }
  } catch (err) {
    box.textContent = `Could not ask the server about its capacity: ${err.message}`;
  }
}

async function refresh() {
  await showSessions();
  await showCapacity();
}

showScenes().then(showCapacity);
showSessions();
setInterval(refresh, 5000);
