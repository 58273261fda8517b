// roomsense web: the room's live map, time travel, the floor board and the terminals.
// Plain JavaScript drawing SVG. Everything that arrives is untrusted text: it is only ever set with
// textContent or as attribute values, never parsed as HTML.
"use strict";

const NS = "http://www.w3.org/2000/svg";
const STALE_AFTER_MS = 2000; // no word from the web agent for this long: the view is not live
const FEED_MAX = 200;
const TRAIL_S = 300;

const S = {
  scene: null,
  rooms: new Map(), // room id -> {scene, svg, layers, zoneEls, tileEls, panel}
  objects: new Map(), // id -> object state
  tiles: new Map(), // "room/floor" -> Map(tile -> [player ids]) (live)
  pastTiles: null, // the same for the moment shown, in the past
  estimates: new Map(), // terminal -> {room, estimate, arrival}
  students: new Map(), // "room/floor/player" -> {name, class, steps, lastSeen, lastTile}
  names: new Map(), // player -> name
  mode: "live", // "live" or "past"
  pastT: null,
  replay: null, // {speed, t, chunk, playing}
  ws: null,
  lastMessage: 0,
  status: null,
  dirty: true,
  selected: null,
  view: "map",
  roomFilter: "all",
  latencies: [], // ms, pose time -> element moved (live)
  frames: [], // ms between frames
  work: [], // ms spent drawing per frame
  lastFrame: 0,
  reconnectMs: 250,
};

// ------------------------------------------------------------------ small helpers

function el(tag, attrs, parent) {
  const node = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, String(v));
  if (parent) parent.appendChild(node);
  return node;
}

function html(tag, attrs, parent, text) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, String(v));
  if (text !== undefined) node.textContent = String(text);
  if (parent) parent.appendChild(node);
  return node;
}

function label(parent, x, y, text, cls) {
  // the map is drawn y up (scale(1,-1)): a label is flipped back at its place
  const t = el("text", { class: cls, transform: `translate(${x},${y}) scale(1,-1)`, "text-anchor": "middle" }, parent);
  t.textContent = String(text);
  return t;
}

function nowS() {
  return (performance.timeOrigin + performance.now()) / 1000;
}

function clock(t) {
  if (t == null) return "?";
  const d = new Date(t * 1000);
  return d.toLocaleTimeString([], { hour12: false }) + "." + String(d.getMilliseconds()).padStart(3, "0").slice(0, 1);
}

function dateClock(t) {
  const d = new Date(t * 1000);
  return d.toLocaleDateString() + " " + d.toLocaleTimeString([], { hour12: false });
}

function hue(text) {
  let h = 0;
  for (const c of String(text)) h = (h * 31 + c.charCodeAt(0)) % 360;
  return h;
}

function num(v, digits = 1) {
  return typeof v === "number" && isFinite(v) ? v.toFixed(digits) : "?";
}

async function getJSON(url) {
  const response = await fetch(url, { cache: "no-store" });
  const body = await response.json();
  if (!response.ok) throw new Error(body && body.error ? body.error : `${url}: HTTP ${response.status}`);
  return body;
}

function inPolygon(x, y, polygon) {
  let inside = false;
  for (let i = 0, j = polygon.length - 1; i < polygon.length; j = i++) {
    const [xi, yi] = polygon[i];
    const [xj, yj] = polygon[j];
    if (yi > y !== yj > y && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}

// ------------------------------------------------------------------ the scene, to scale

function drawRoom(room, container) {
  const panel = html("div", { class: "room", "data-room": room.id }, container);
  const title = html("h2", {}, panel, room.id + " ");
  html("span", { class: "muted" }, title, room.description || "");
  const [x0, y0, x1, y1] = room.bounds;
  const pad = 40;
  const svg = el("svg", {
    viewBox: `${x0 - pad} ${-(y1 + pad)} ${x1 - x0 + 2 * pad} ${y1 - y0 + 2 * pad}`,
    "data-room": room.id,
    role: "img",
  }, panel);
  el("title", {}, svg).textContent = `the room ${room.id}, to scale`;
  // labels keep a readable size whatever the room's size: 12 px on a 6 m wide room, more on larger ones
  const unit = Math.max(1, (x1 - x0 + 2 * pad) / 600);
  svg.style.fontSize = `${12 * unit}px`;
  const world = el("g", { transform: "scale(1,-1)" }, svg);
  const layers = {};
  for (const name of ["carpets", "grids", "floors", "zones", "links", "objects", "labels"]) {
    layers[name] = el("g", { class: `layer-${name}` }, world);
  }
  for (const carpet of room.carpets) {
    const g = el("g", {
      class: "carpet", "data-carpet": carpet.id,
      transform: `translate(${carpet.origin[0]},${carpet.origin[1]}) rotate(${carpet.rotation})`,
    }, layers.carpets);
    for (const [px, py, w, h] of carpet.pads) el("rect", { class: "pad", x: px, y: py, width: w, height: h }, g);
    const [tw, th] = carpet.tag_size;
    for (const [tx, ty] of carpet.tags) {
      el("rect", { class: "tag", x: tx - tw / 2, y: ty - th / 2, width: tw, height: th }, g);
    }
    el("rect", { class: "carpet-edge", x: 0, y: 0, width: carpet.width, height: carpet.height }, g);
  }
  for (const grid of room.grids) {
    const g = el("g", { class: "grid", "data-grid": grid.id }, layers.grids);
    el("rect", { class: "grid-edge", x: grid.origin[0], y: grid.origin[1], width: grid.length, height: grid.width }, g);
    for (let gx = 0; gx <= grid.length + 1e-6; gx += grid.spacing) {
      for (let gy = 0; gy <= grid.width + 1e-6; gy += grid.spacing) {
        el("circle", { class: "grid-tag", cx: grid.origin[0] + gx, cy: grid.origin[1] + gy, r: 4 }, g);
      }
    }
  }
  const tileEls = new Map();
  for (const floor of room.floors) {
    const g = el("g", { class: "floor", "data-floor": floor.id }, layers.floors);
    for (const tile of floor.tiles) {
      const rect = el("rect", {
        class: "tile", "data-tile": tile.tile, x: tile.x + 1, y: tile.y + 1,
        width: floor.tile_width - 2, height: floor.tile_height - 2,
      }, g);
      label(g, tile.x + 8, tile.y + floor.tile_height - 12, tile.tile, "tile-label");
      const who = label(g, tile.x + floor.tile_width / 2, tile.y + floor.tile_height / 2, "", "player-label");
      tileEls.set(`${floor.id}/${tile.tile}`, { rect, who });
    }
  }
  const zoneEls = new Map();
  for (const zone of room.zones) {
    const h = hue(zone.kind || zone.id);
    const poly = el("polygon", {
      class: "zone", "data-zone": zone.id, points: zone.polygon.map((p) => p.join(",")).join(" "),
      fill: `hsl(${h},70%,55%)`, stroke: `hsl(${h},60%,40%)`,
    }, layers.zones);
    const cx = zone.polygon.reduce((s, p) => s + p[0], 0) / zone.polygon.length;
    const top = Math.max(...zone.polygon.map((p) => p[1]));
    const text = label(layers.labels, cx, top - 14, zone.id, "zone-label");
    zoneEls.set(zone.id, { poly, text });
  }
  // a metre to scale, under the room's lower left corner
  const bar = el("g", { class: "scale-bar" }, layers.labels);
  el("path", { d: `M ${x0} ${y0 - pad / 2} h 100 M ${x0} ${y0 - pad / 2 - 5} v 10 M ${x0 + 100} ${y0 - pad / 2 - 5} v 10` }, bar);
  label(bar, x0 + 50, y0 - pad / 2 - 6 * unit, "1 m", "scale-label");
  const legend = html("p", { class: "legend muted" }, panel);
  for (const [cls, text] of [["near", "near"], ["facing", "faces"], ["lost", "lost or lifted"], ["sigma", "σ of the pose"]]) {
    html("span", { class: `key key-${cls}` }, legend, text);
  }
  return { scene: room, svg, layers, zoneEls, tileEls, panel, unit };
}

function objectShape(id) {
  for (const room of S.scene.rooms) {
    for (const o of room.objects) if (o.id === id) return { a: o.a, b: o.b, kind: o.kind };
    for (const t of room.terminals) if (t.id === id) return { a: 30, b: 30, kind: "terminal" };
  }
  return { a: 30, b: 30, kind: "" };
}

function ensureObject(id, room) {
  let o = S.objects.get(id);
  if (!o) {
    o = {
      id, room, shape: objectShape(id), pose: null, past: null, zones: new Set(), near: new Map(),
      facing: new Map(), alive: null, lifted: false, last_event: "", el: null, pending: null,
    };
    S.objects.set(id, o);
  }
  if (room && o.room !== room) {
    o.room = room;
    if (o.el) o.el.remove(), (o.el = null);
  }
  return o;
}

function makeObjectEl(o) {
  const room = S.rooms.get(o.room);
  if (!room) return null;
  const { a, b, kind } = o.shape;
  const h = hue(o.id);
  const g = el("g", { class: "object", "data-object": o.id, "data-room": o.room, tabindex: 0 }, room.layers.objects);
  const sigma = el("circle", { class: "sigma", r: 1, cx: 0, cy: 0 }, g);
  const rot = el("g", {}, g);
  el("rect", { class: "body", x: -a / 2, y: -b / 2, width: a, height: b, rx: 3, fill: `hsl(${h},55%,62%)` }, rot);
  el("path", { class: "arrow", d: `M 0 0 L ${a / 2 + 14} 0 M ${a / 2 + 6} -6 L ${a / 2 + 14} 0 L ${a / 2 + 6} 6` }, rot);
  const text = label(g, 0, -b / 2 - 14 * room.unit, o.id, "label");
  const title = el("title", {}, g);
  title.textContent = o.id;
  g.addEventListener("click", () => select(o.id));
  g.addEventListener("keydown", (e) => { if (e.key === "Enter") select(o.id); });
  o.el = g;
  o.parts = { sigma, rot, text };
  return g;
}

// ------------------------------------------------------------------ live state

function applyPose(o, pose, arrival) {
  o.pose = pose;
  if (pose.room && S.rooms.has(pose.room) && pose.room !== o.room) ensureObject(o.id, pose.room);
  if (o.alive === null) o.alive = true;
  o.lifted = false;
  o.pending = pose.time;
  o.arrival = arrival;
  S.dirty = true;
}

function applyMessage(item) {
  if (item.token) return applyToken(item);
  const msg = item.msg;
  if (!msg || typeof msg !== "object") return;
  const room = item.room;
  switch (msg.type) {
    case "pose":
      return applyPose(ensureObject(msg.object, room), msg, item.arrival);
    case "object-appeared": case "object-placed": case "object-moved": {
      const o = ensureObject(msg.object, room);
      o.last_event = msg.type; o.lifted = false; o.alive = true; S.dirty = S.linksDirty = true;
      return;
    }
    case "object-lifted": {
      const o = ensureObject(msg.object, room);
      o.last_event = msg.type; o.lifted = true; S.dirty = S.linksDirty = true;
      return feed(item);
    }
    case "zone-entered": ensureObject(msg.object, room).zones.add(msg.zone); S.dirty = S.linksDirty = true;
      return feed(item);
    case "zone-left": ensureObject(msg.object, room).zones.delete(msg.zone); S.dirty = S.linksDirty = true;
      return feed(item);
    case "proximity-began": {
      ensureObject(msg.object, room).near.set(msg.other, msg.distance);
      ensureObject(msg.other, room).near.set(msg.object, msg.distance);
      S.dirty = S.linksDirty = true;
      return feed(item);
    }
    case "proximity-ended": {
      ensureObject(msg.object, room).near.delete(msg.other);
      ensureObject(msg.other, room).near.delete(msg.object);
      S.dirty = S.linksDirty = true;
      return feed(item);
    }
    case "facing-began": ensureObject(msg.object, room).facing.set(msg.target, msg.target_kind); S.dirty = S.linksDirty = true;
      return feed(item);
    case "facing-ended": ensureObject(msg.object, room).facing.delete(msg.target); S.dirty = S.linksDirty = true;
      return feed(item);
    case "object-lost": {
      const o = ensureObject(msg.object, room);
      o.alive = false; o.zones.clear(); o.near.clear(); o.facing.clear(); S.dirty = S.linksDirty = true;
      return feed(item);
    }
    case "object-left-room": return feed(item);
    case "object-entered-room": ensureObject(msg.object, room); S.dirty = S.linksDirty = true;
      return feed(item);
    case "occupancy": return applyOccupancy(room, msg);
    case "player-entered": countStep(room, msg);
      return feed(item);
    case "player-left": return feed(item);
    case "location-estimate":
      S.estimates.set(msg.terminal, { room, estimate: msg, arrival: item.arrival }); S.dirty = S.linksDirty = true;
      return;
    default:
  }
}

function applyToken(item) {
  const [kind, id] = item.token.split("/");
  if (kind === "object" || kind === "terminal") {
    const o = ensureObject(id, item.room);
    o.alive = item.alive;
    S.dirty = S.linksDirty = true;
  }
}

function applyOccupancy(room, msg) {
  const tiles = new Map();
  for (const entry of msg.tiles) {
    if (!tiles.has(entry.tile)) tiles.set(entry.tile, []);
    tiles.get(entry.tile).push(entry.player);
  }
  S.tiles.set(`${room}/${msg.floor}`, tiles);
  S.dirty = S.linksDirty = true;
}

function countStep(room, msg) {
  const s = S.students.get(`${room}/${msg.floor}/${msg.object}`);
  if (s) { s.steps += 1; s.lastTile = msg.tile; s.lastSeen = msg.time; }
}

function studentName(player) {
  return S.names.get(player) || player;
}

function eventText(msg) {
  // one line of the feed for a message, or null when it is not one for the feed
  switch (msg.type) {
    case "object-lifted": return `${msg.object} lifted`;
    case "zone-entered": return `${msg.object} entered ${msg.zone}`;
    case "zone-left": return `${msg.object} left ${msg.zone}`;
    case "proximity-began": return `${msg.object} near ${msg.other} (${num(msg.distance, 0)} cm)`;
    case "proximity-ended": return `${msg.object} no longer near ${msg.other}`;
    case "facing-began": return `${msg.object} faces ${msg.target_kind} ${msg.target}`;
    case "facing-ended": return `${msg.object} stopped facing ${msg.target}`;
    case "object-lost": return `${msg.object} lost (its agent is gone)`;
    case "object-left-room": return `${msg.object} left for ${msg.to_room}`;
    case "object-entered-room": return `${msg.object} came in from ${msg.from_room}`;
    case "player-entered": return `${studentName(msg.object)} stepped on tile ${msg.tile} (${msg.floor})`;
    case "player-left": return `${studentName(msg.object)} left tile ${msg.tile} (${msg.floor})`;
    default: return null;
  }
}

function feed(item, list) {
  const text = eventText(item.msg);
  if (text == null) return;
  list = list || document.getElementById("feed");
  const li = html("li", { "data-kind": item.msg.type }, null);
  html("time", {}, li, clock(item.msg.time));
  const rooms = S.scene && S.scene.rooms.length > 1 && item.room ? `${item.room}: ` : "";
  html("span", {}, li, rooms + text);
  list.insertBefore(li, list.firstChild);
  while (list.childElementCount > FEED_MAX) list.lastChild.remove();
}

function showPastFeed(events) {
  const list = document.getElementById("feed-past");
  list.replaceChildren();
  for (const msg of events) feed({ msg, room: msg.room || "" }, list);
}

// ------------------------------------------------------------------ drawing

function draw() {
  const started = performance.now();
  const past = S.mode === "past";
  const moved = [];
  for (const o of S.objects.values()) {
    const pose = past ? o.past : o.pose;
    if (!pose) {
      if (o.el) o.el.setAttribute("display", "none");
      continue;
    }
    if (!o.el && !makeObjectEl(o)) continue;
    const g = o.el;
    const flags = `${past}|${o.alive}|${o.lifted}|${S.selected === o.id}|${[...o.zones].join()}`;
    if (o.drawnPose === pose && o.drawnFlags === flags) continue; // nothing new to draw
    o.drawnPose = pose;
    o.drawnFlags = flags;
    if (o.near.size || o.facing.size || S.linkCount || past) S.linksDirty = true;
    g.removeAttribute("display");
    const heading = pose.heading == null ? 0 : pose.heading;
    g.setAttribute("transform", `translate(${pose.x},${pose.y})`);
    g.setAttribute("data-x", pose.x.toFixed(2));
    g.setAttribute("data-y", pose.y.toFixed(2));
    g.setAttribute("data-heading", pose.heading == null ? "" : pose.heading.toFixed(1));
    g.setAttribute("data-time", String(pose.time));
    o.parts.rot.setAttribute("transform", `rotate(${heading})`);
    o.parts.rot.querySelector(".arrow").setAttribute("display", pose.heading == null ? "none" : "inline");
    o.parts.sigma.setAttribute("r", Math.max(1, pose.sigma_xy || 0).toFixed(2));
    const zones = past ? pastZones(o, pose) : o.zones;
    g.setAttribute("data-zones", [...zones].sort().join(" "));
    g.classList.toggle("lost", !past && o.alive === false);
    g.classList.toggle("lifted", !past && o.lifted);
    g.classList.toggle("past", past);
    g.classList.toggle("selected", S.selected === o.id);
    if (!past && o.pending != null) moved.push(o.pending), (o.pending = null);
  }
  if (S.linksDirty) { S.linksDirty = false; drawLinks(past); }
  drawZones(past);
  drawTiles(past);
  drawBoards(past);
  drawTerminals();
  if (S.selected) showDetails(S.selected);
  const done = nowS();
  for (const t of moved) S.latencies.push((done - t) * 1000);
  if (S.latencies.length > 200000) S.latencies.splice(0, 100000);
  S.work.push(performance.now() - started);
  if (S.work.length > 20000) S.work.splice(0, 10000);
}

function pastZones(o, pose) {
  const room = S.rooms.get(o.room);
  const found = new Set();
  if (!room) return found;
  for (const zone of room.scene.zones) if (inPolygon(pose.x, pose.y, zone.polygon)) found.add(zone.id);
  return found;
}

function poseOf(id, past) {
  const o = S.objects.get(id);
  if (!o) return null;
  return past ? o.past : o.pose;
}

function drawLinks(past) {
  for (const room of S.rooms.values()) room.layers.links.replaceChildren();
  for (const o of S.objects.values()) {
    const pose = poseOf(o.id, past);
    const room = S.rooms.get(o.room);
    if (!pose || !room || (!past && o.alive === false)) continue;
    const near = past ? pastNear(o, pose, room) : [...o.near.keys()];
    for (const other of near) {
      const q = poseOf(other, past);
      if (!q || other < o.id) continue;
      el("line", { class: "near", "data-a": o.id, "data-b": other, x1: pose.x, y1: pose.y, x2: q.x, y2: q.y }, room.layers.links);
    }
    const facing = past ? [] : [...o.facing.entries()];
    for (const [target, kind] of facing) {
      let tx = null, ty = null;
      if (kind === "zone") {
        const zone = room.scene.zones.find((z) => z.id === target);
        if (zone) {
          tx = zone.polygon.reduce((s, p) => s + p[0], 0) / zone.polygon.length;
          ty = zone.polygon.reduce((s, p) => s + p[1], 0) / zone.polygon.length;
        }
      } else {
        const q = poseOf(target, past);
        if (q) tx = q.x, ty = q.y;
      }
      if (tx == null) continue;
      const d = Math.hypot(tx - pose.x, ty - pose.y);
      const bearing = Math.atan2(ty - pose.y, tx - pose.x);
      const half = ((room.scene.context.facing_deg || 30) * Math.PI) / 180 / 2;
      const r = Math.max(20, d);
      const p1 = [pose.x + r * Math.cos(bearing - half), pose.y + r * Math.sin(bearing - half)];
      const p2 = [pose.x + r * Math.cos(bearing + half), pose.y + r * Math.sin(bearing + half)];
      el("path", {
        class: "facing", "data-viewer": o.id, "data-target": target,
        d: `M ${pose.x} ${pose.y} L ${p1[0]} ${p1[1]} A ${r} ${r} 0 0 1 ${p2[0]} ${p2[1]} Z`,
      }, room.layers.links);
    }
  }
  S.linkCount = 0;
  for (const room of S.rooms.values()) S.linkCount += room.layers.links.childElementCount;
  if (S.trail && S.rooms.has(S.trail.room)) {
    const points = S.trail.rows.map((row) => `${row[1]},${row[2]}`).join(" ");
    el("polyline", { class: "trail", "data-trail": S.trail.object, points }, S.rooms.get(S.trail.room).layers.links);
  }
}

function pastNear(o, pose, room) {
  const limit = room.scene.context.proximity_cm || 150;
  const found = [];
  for (const other of S.objects.values()) {
    if (other.id === o.id || other.room !== o.room || !other.past) continue;
    if (Math.hypot(other.past.x - pose.x, other.past.y - pose.y) <= limit) found.push(other.id);
  }
  return found;
}

function drawZones(past) {
  for (const room of S.rooms.values()) {
    const count = new Map();
    for (const o of S.objects.values()) {
      if (o.room !== room.scene.id) continue;
      const pose = poseOf(o.id, past);
      if (!pose || (!past && o.alive === false)) continue;
      for (const z of past ? pastZones(o, pose) : o.zones) count.set(z, (count.get(z) || 0) + 1);
    }
    for (const [id, { poly, text }] of room.zoneEls) {
      const n = count.get(id) || 0;
      poly.classList.toggle("occupied", n > 0);
      poly.setAttribute("data-count", n);
      text.textContent = n ? `${id} (${n})` : id;
    }
  }
}

function tilesNow(past) {
  return past && S.pastTiles ? S.pastTiles : S.tiles;
}

function drawTiles(past) {
  const tiles = tilesNow(past);
  for (const room of S.rooms.values()) {
    for (const [key, { rect, who }] of room.tileEls) {
      const [floor, tile] = key.split("/");
      const players = (tiles.get(`${room.scene.id}/${floor}`) || new Map()).get(Number(tile)) || [];
      rect.classList.toggle("occupied", players.length > 0);
      who.textContent = players.map(studentName).join(", ");
    }
  }
}

// ------------------------------------------------------------------ the floor board

function buildBoards() {
  const boards = document.getElementById("boards");
  boards.replaceChildren();
  for (const room of S.scene.rooms) {
    for (const floor of room.floors) {
      const box = html("div", { class: "board", "data-floor": floor.id, "data-room": room.id }, boards);
      html("h2", {}, box, `${floor.id} `).appendChild(html("span", { class: "muted" }, null, `${room.id}, ${floor.tiles.length} tiles`));
      const grid = html("div", { class: "board-grid" }, box);
      grid.style.gridTemplateColumns = `repeat(${floor.columns}, minmax(6rem, 1fr))`;
      // row 1 is at the floor's origin (y up): the board shows the last row on top, as the map does
      const rows = Math.ceil(floor.tiles.length / floor.columns);
      for (let r = rows - 1; r >= 0; r--) {
        for (let c = 0; c < floor.columns; c++) {
          const n = r * floor.columns + c + 1;
          if (n > floor.tiles.length) { html("div", {}, grid); continue; }
          const tile = html("div", { class: "board-tile", "data-tile": n }, grid);
          html("div", { class: "n" }, tile, `tile ${n}`);
          html("div", { class: "who" }, tile, "");
        }
      }
      const table = html("table", { class: "summary" }, box);
      const head = html("tr", {}, html("thead", {}, table));
      for (const h of ["child", "class", "on tile", "steps", "last step"]) html("th", {}, head, h);
      const body = html("tbody", {}, table);
      for (const [player, s] of Object.entries(floor.students)) {
        const row = html("tr", { "data-player": player }, body);
        html("td", {}, row, s.name);
        html("td", {}, row, s.class || "");
        html("td", { class: "tile-now" }, row, "");
        html("td", { class: "steps" }, row, "0");
        html("td", { class: "last" }, row, "");
      }
    }
  }
}

function drawBoards(past) {
  if (S.view !== "floor") return;
  const tiles = tilesNow(past);
  for (const box of document.querySelectorAll(".board")) {
    const floor = box.getAttribute("data-floor");
    const room = box.getAttribute("data-room");
    const occupied = tiles.get(`${room}/${floor}`) || new Map();
    const standing = new Map();
    for (const [tile, players] of occupied) for (const p of players) standing.set(p, tile);
    for (const tile of box.querySelectorAll(".board-tile")) {
      const players = occupied.get(Number(tile.getAttribute("data-tile"))) || [];
      tile.classList.toggle("occupied", players.length > 0);
      tile.querySelector(".who").textContent = players.map(studentName).join(", ");
    }
    for (const row of box.querySelectorAll("tr[data-player]")) {
      const player = row.getAttribute("data-player");
      const s = S.students.get(`${room}/${floor}/${player}`);
      row.querySelector(".tile-now").textContent = standing.has(player) ? String(standing.get(player)) : "—";
      row.querySelector(".steps").textContent = s ? String(s.steps) : "0";
      row.querySelector(".last").textContent = s && s.lastSeen ? `${clock(s.lastSeen)} (tile ${s.lastTile})` : "";
    }
  }
}

// ------------------------------------------------------------------ terminals

function drawTerminals() {
  if (S.view !== "terminals") return;
  const body = document.querySelector("#terminal-table tbody");
  const rows = [];
  for (const room of S.scene.rooms) for (const t of room.terminals) rows.push([room.id, t]);
  body.replaceChildren();
  for (const [room, t] of rows) {
    const found = S.estimates.get(t.id);
    const o = S.objects.get(t.id);
    const e = found ? found.estimate : null;
    const pose = o && o.pose;
    const row = html("tr", { "data-terminal": t.id }, body);
    html("td", {}, row, t.id);
    html("td", {}, row, room);
    html("td", {}, row, e ? e.algorithm : t.algorithm);
    html("td", {}, row, e ? num(e.x) : pose ? num(pose.x) : "—");
    html("td", {}, row, e ? num(e.y) : pose ? num(pose.y) : "—");
    html("td", {}, row, e && e.error_estimate != null ? num(e.error_estimate) : pose ? num(pose.sigma_xy) : "—");
    html("td", {}, row, e && e.tags_used ? String(e.tags_used.length) : "");
    const t0 = e ? e.time : pose ? pose.time : null;
    html("td", {}, row, t0 ? `${num(nowS() - t0, 1)} s` : "");
  }
}

// ------------------------------------------------------------------ details and trail

function select(id) {
  S.selected = id;
  S.trail = null;
  loadTrail(id);
  S.dirty = S.linksDirty = true;
}

async function loadTrail(id) {
  const o = S.objects.get(id);
  const note = document.getElementById("details-trail");
  note.textContent = "loading the last minutes…";
  const to = S.mode === "past" && S.pastT ? `&to=${S.pastT}` : "";
  try {
    const found = await getJSON(`/api/trajectory?object=${encodeURIComponent(id)}&seconds=${TRAIL_S}${to}`);
    if (S.selected !== id) return;
    S.trail = { object: id, room: o ? o.room : null, rows: found.rows || [] };
    note.textContent = `trail: ${found.count} poses over the last ${TRAIL_S / 60} minutes`;
  } catch (error) {
    note.textContent = `no trail: ${error.message}`;
  }
  S.dirty = S.linksDirty = true;
}

function showDetails(id) {
  const o = S.objects.get(id);
  const box = document.getElementById("details");
  if (!o) { box.hidden = true; return; }
  box.hidden = false;
  document.getElementById("details-title").textContent = id;
  const past = S.mode === "past";
  const pose = past ? o.past : o.pose;
  const fields = [
    ["kind", o.shape.kind || "—"],
    ["room", o.room],
    ["state", past ? `as at ${clock(S.pastT)}` : o.alive === false ? "lost" : o.lifted ? "lifted" : "live"],
    ["x, y", pose ? `${num(pose.x)}, ${num(pose.y)} cm` : "—"],
    ["heading", pose && pose.heading != null ? `${num(pose.heading)}° ±${num(pose.sigma_heading)}` : "—"],
    ["σ", pose ? `${num(pose.sigma_xy)} cm` : "—"],
    ["readers", pose && pose.readers ? pose.readers.join(", ") : "—"],
    ["estimator", pose ? pose.estimator || "—" : "—"],
    ["zones", [...(past && pose ? pastZones(o, pose) : o.zones)].join(", ") || "—"],
    ["near", past ? "—" : [...o.near.keys()].join(", ") || "—"],
    ["faces", past ? "—" : [...o.facing.keys()].join(", ") || "—"],
    ["last event", o.last_event || "—"],
    ["pose at", pose ? clock(pose.time) : "—"],
  ];
  const dl = document.getElementById("details-fields");
  dl.replaceChildren();
  for (const [k, v] of fields) { html("dt", {}, dl, k); html("dd", { "data-field": k }, dl, v); }
}

// ------------------------------------------------------------------ the stream

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}/ws`);
  S.ws = ws;
  ws.onopen = () => { S.reconnectMs = 250; loadNow(); };
  ws.onmessage = (event) => {
    S.lastMessage = performance.now();
    let message;
    try { message = JSON.parse(event.data); } catch (_) { return; }
    if (message.type === "live") for (const item of message.items) applyMessage(item);
    else if (message.type === "status" || message.type === "hello") S.status = message;
    else if (message.type === "bye") S.bye = message.reason;
  };
  ws.onclose = (event) => {
    if (S.ws === ws) S.ws = null;
    S.closeReason = event.reason || "";
    setTimeout(connect, S.reconnectMs);
    S.reconnectMs = Math.min(S.reconnectMs * 2, 4000);
  };
}

async function loadNow() {
  try {
    const now = await getJSON("/api/now");
    S.status = now.status;
    for (const [room, objects] of Object.entries(now.rooms)) {
      if (!Array.isArray(objects)) continue;
      for (const view of objects) {
        const o = ensureObject(view.id, room);
        if (view.pose && (!o.pose || o.pose.time <= view.pose.time)) o.pose = view.pose;
        o.alive = view.alive;
        o.lifted = !!view.lifted;
        o.last_event = view.last_event || o.last_event;
        o.zones = new Set(view.zones || []);
        o.near = new Map((view.near || []).map((n) => [n, null]));
        o.facing = new Map((view.facing || []).map((f) => [f.target, f.kind]));
      }
    }
    S.dirty = S.linksDirty = true;
  } catch (error) {
    console.warn("snapshot:", error.message);
  }
}

function staleness() {
  // why the view is not live, or "" when it is
  if (!S.ws || S.ws.readyState !== WebSocket.OPEN) {
    const why = S.bye || S.closeReason || "the connection to the web agent is lost";
    return `Not live: ${why}; reconnecting… (what you see is from ${clock(S.lastLive)})`;
  }
  if (performance.now() - S.lastMessage > STALE_AFTER_MS) {
    return `Not live: no word from the web agent for ${((performance.now() - S.lastMessage) / 1000).toFixed(0)} s`;
  }
  const status = S.status;
  if (status && status.router === false) return "Not live: the web agent has lost the room's Zenoh router (the room stopped?)";
  if (status && status.agents) {
    // a room whose agents are all gone has stopped (the web agents themselves do not count)
    const stopped = [...S.rooms.keys()].filter(
      (room) => !(status.agents[room] || []).some((agent) => !agent.startsWith("web/")),
    );
    if (stopped.length) return `Not live: no agent of ${stopped.join(", ")} is running (the room stopped)`;
  }
  return "";
}

function checkLive() {
  const why = staleness();
  const banner = document.getElementById("banner");
  const pill = document.getElementById("connection");
  if (why) {
    banner.hidden = false;
    banner.textContent = why;
    document.body.classList.add("stale");
    pill.dataset.state = "stale";
    pill.textContent = "not live";
  } else {
    banner.hidden = true;
    banner.textContent = "";
    document.body.classList.remove("stale");
    S.lastLive = nowS();
    pill.dataset.state = S.mode === "past" ? "past" : "live";
    pill.textContent = S.mode === "past" ? "history" : "live";
  }
}

// ------------------------------------------------------------------ time travel

async function loadSpan() {
  try {
    const span = await getJSON("/api/span");
    const slider = document.getElementById("slider");
    const first = span.first == null ? span.now - 600 : span.first; // a room without poses (a floor): the last 10 minutes
    slider.min = String(first);
    slider.max = String(span.now);
    if (S.mode === "live") slider.value = String(span.now);
  } catch (error) {
    console.warn("span:", error.message);
  }
}

function goLive() {
  S.mode = "live";
  S.replay = null;
  S.pastT = null;
  S.pastTiles = null;
  for (const o of S.objects.values()) o.past = null;
  document.getElementById("live").classList.add("on");
  document.getElementById("pause").hidden = true;
  for (const b of document.querySelectorAll(".speed")) b.classList.remove("on");
  document.getElementById("clock").textContent = "live";
  document.body.dataset.mode = "live";
  document.getElementById("feed").hidden = false;
  document.getElementById("feed-past").hidden = true;
  document.getElementById("feed-title").textContent = "Context events";
  checkLive();
  loadSpan();
  if (S.selected) loadTrail(S.selected);
  S.dirty = S.linksDirty = true;
}

async function showAt(t) {
  S.mode = "past";
  S.pastT = t;
  document.body.dataset.mode = "past";
  checkLive();
  document.getElementById("live").classList.remove("on");
  document.getElementById("clock").textContent = dateClock(t);
  let found;
  try {
    found = await getJSON(`/api/at?t=${t}`);
  } catch (error) {
    document.getElementById("clock").textContent = `${dateClock(t)}: ${error.message}`;
    return;
  }
  if (S.pastT !== t) return; // a later pick won
  for (const o of S.objects.values()) o.past = null;
  for (const [id, answer] of Object.entries(found.objects)) {
    if (!answer || !answer.pose) continue;
    const o = ensureObject(id, answer.room || undefined);
    o.past = answer.pose;
  }
  S.pastTiles = tilesFrom(found.tiles);
  showPastFeed(found.events || []);
  document.getElementById("feed").hidden = true;
  document.getElementById("feed-past").hidden = false;
  document.getElementById("feed-title").textContent = `Context events up to ${clock(t)}`;
  document.body.dataset.shown = String(t);
  S.dirty = S.linksDirty = true;
}

function tilesFrom(byFloor) {
  const tiles = new Map();
  for (const room of S.scene.rooms) {
    for (const floor of room.floors) {
      const map = new Map();
      for (const entry of byFloor[floor.id] || []) {
        if (!map.has(entry.tile)) map.set(entry.tile, []);
        map.get(entry.tile).push(entry.player);
      }
      tiles.set(`${room.id}/${floor.id}`, map);
    }
  }
  return tiles;
}

async function play(speed) {
  const slider = document.getElementById("slider");
  const start = S.mode === "past" && S.pastT ? S.pastT : Number(slider.min);
  await showAt(start);
  S.replay = { speed, t: start, wall: performance.now(), chunk: null, loading: false };
  for (const b of document.querySelectorAll(".speed")) b.classList.toggle("on", Number(b.dataset.speed) === speed);
  document.getElementById("pause").hidden = false;
  await loadChunk(start);
}

async function loadChunk(from) {
  const r = S.replay;
  if (!r || r.loading) return;
  r.loading = true;
  const to = Math.min(from + Math.max(60, r.speed * 60), nowS());
  try {
    const found = await getJSON(`/api/replay?from=${from}&to=${to}`);
    if (S.replay !== r) return;
    r.chunk = found;
    r.index = {};
  } catch (error) {
    document.getElementById("clock").textContent = `replay: ${error.message}`;
    S.replay = null;
  } finally {
    r.loading = false;
  }
}

function stepReplay() {
  const r = S.replay;
  if (!r || !r.chunk) return;
  const wall = performance.now();
  r.t += ((wall - r.wall) / 1000) * r.speed;
  r.wall = wall;
  if (r.t >= nowS() - 0.5) return goLive();
  S.pastT = r.t;
  document.getElementById("clock").textContent = `${dateClock(r.t)} (${r.speed}×)`;
  document.getElementById("slider").value = String(r.t);
  for (const [id, path] of Object.entries(r.chunk.objects)) {
    if (!path || !path.rows || !path.rows.length) continue;
    const rows = path.rows;
    let lo = 0, hi = rows.length - 1;
    if (rows[0][0] > r.t) continue;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (rows[mid][0] <= r.t) lo = mid; else hi = mid - 1; }
    const [t, x, y, heading] = rows[lo];
    const o = ensureObject(id);
    const prev = o.past || {};
    o.past = { ...prev, object: id, time: t, x, y, heading, sigma_xy: prev.sigma_xy || 2 };
  }
  const pastFeed = document.getElementById("feed-past");
  for (const e of r.chunk.context_events || []) {
    const key = `c${e.seq}/${e.object}`;
    if (e.time > r.t || (r.applied && r.applied.has(key))) continue;
    r.applied = r.applied || new Set();
    r.applied.add(key);
    feed({ msg: e, room: e.room || "" }, pastFeed);
  }
  document.getElementById("feed-title").textContent = `Context events up to ${clock(r.t)}`;
  for (const e of r.chunk.floor_events) {
    if (e.time > r.t || (r.applied && r.applied.has(e.seq + e.object))) continue;
    r.applied = r.applied || new Set();
    r.applied.add(e.seq + e.object);
    applyPastFloorEvent(e);
  }
  if (r.t >= r.chunk.to && !r.loading) loadChunk(r.chunk.to);
  S.dirty = S.linksDirty = true;
}

function applyPastFloorEvent(e) {
  if (!S.pastTiles) return;
  for (const room of S.scene.rooms) {
    const tiles = S.pastTiles.get(`${room.id}/${e.floor}`);
    if (!tiles) continue;
    for (const [tile, players] of tiles) {
      const i = players.indexOf(e.object);
      if (i >= 0) players.splice(i, 1);
      if (!players.length) tiles.delete(tile);
    }
    if (e.type === "player-entered") {
      if (!tiles.has(e.tile)) tiles.set(e.tile, []);
      tiles.get(e.tile).push(e.object);
    }
  }
}

// ------------------------------------------------------------------ views

function route() {
  const [view, room] = (location.hash.replace(/^#/, "") || "map").split("/");
  S.view = ["map", "floor", "terminals"].includes(view) ? view : "map";
  S.roomFilter = room || "all";
  for (const v of ["map", "floor", "terminals"]) document.getElementById(`view-${v}`).hidden = v !== S.view && !(v === "map" && S.view === "terminals");
  for (const a of document.querySelectorAll("#views a")) a.classList.toggle("on", a.dataset.view === S.view);
  for (const [id, room] of S.rooms) {
    const shown = S.roomFilter === "all" || S.roomFilter === id;
    const grid = room.scene.grids.length > 0;
    room.panel.hidden = !shown || (S.view === "terminals" && !grid);
  }
  for (const b of document.querySelectorAll("#rooms button")) b.classList.toggle("on", b.dataset.room === S.roomFilter);
  S.dirty = S.linksDirty = true;
}

function buildRooms() {
  const nav = document.getElementById("rooms");
  if (S.scene.rooms.length < 2) return;
  nav.hidden = false;
  for (const id of ["all", ...S.scene.rooms.map((r) => r.id)]) {
    const b = html("button", { type: "button", "data-room": id }, nav, id === "all" ? "all rooms" : id);
    b.addEventListener("click", () => { location.hash = `${S.view}/${id}`; });
  }
}

function frame(t) {
  if (S.lastFrame) {
    S.frames.push(t - S.lastFrame);
    if (S.frames.length > 20000) S.frames.splice(0, 10000);
  }
  S.lastFrame = t;
  if (S.replay) stepReplay();
  if (S.dirty) { S.dirty = false; draw(); }
  requestAnimationFrame(frame);
}

async function main() {
  S.scene = await getJSON("/api/scene");
  const title = S.scene.rooms.length === 1 ? `${S.scene.site}/${S.scene.rooms[0].id}` : `${S.scene.site}: ${S.scene.rooms.length} rooms`;
  document.getElementById("title").textContent = `roomsense · ${title}`;
  document.title = `roomsense · ${title}`;
  const maps = document.getElementById("maps");
  for (const room of S.scene.rooms) {
    S.rooms.set(room.id, drawRoom(room, maps));
    for (const o of room.objects) ensureObject(o.id, room.id);
    for (const t of room.terminals) ensureObject(t.id, room.id);
    for (const floor of room.floors) {
      for (const [player, s] of Object.entries(floor.students)) {
        S.students.set(`${room.id}/${floor.id}/${player}`, { name: s.name, class: s.class, steps: 0, lastSeen: null, lastTile: null });
        S.names.set(player, s.name);
      }
    }
  }
  const hasFloors = S.scene.rooms.some((r) => r.floors.length);
  const hasTerminals = S.scene.rooms.some((r) => r.terminals.length || r.grids.length);
  document.querySelector('#views a[data-view="floor"]').hidden = !hasFloors;
  document.querySelector('#views a[data-view="terminals"]').hidden = !hasTerminals;
  buildRooms();
  buildBoards();
  window.addEventListener("hashchange", route);
  route();
  document.getElementById("live").addEventListener("click", goLive);
  document.getElementById("pause").addEventListener("click", () => {
    S.replay = null;
    document.getElementById("pause").hidden = true;
    for (const b of document.querySelectorAll(".speed")) b.classList.remove("on");
  });
  for (const b of document.querySelectorAll(".speed")) b.addEventListener("click", () => play(Number(b.dataset.speed)));
  const slider = document.getElementById("slider");
  let pick = null;
  slider.addEventListener("input", () => {
    S.replay = null;
    clearTimeout(pick);
    pick = setTimeout(() => showAt(Number(slider.value)), 80);
  });
  const closeDetails = () => {
    S.selected = null; S.trail = null; document.getElementById("details").hidden = true; S.dirty = S.linksDirty = true;
  };
  document.getElementById("details-close").addEventListener("click", closeDetails);
  document.addEventListener("keydown", (e) => { if (e.key === "Escape") closeDetails(); });
  S.lastLive = nowS();
  connect();
  loadSpan();
  setInterval(checkLive, 250);
  setInterval(() => { if (S.mode === "live") loadSpan(); }, 10000);
  requestAnimationFrame(frame);
}

function percentile(values, p) {
  if (!values.length) return null;
  const sorted = [...values].sort((a, b) => a - b);
  return sorted[Math.min(sorted.length - 1, Math.floor((p / 100) * sorted.length))];
}

// what the tests and bench/web.py read
window.roomsense = {
  state: S,
  showAt,
  goLive,
  play,
  stats() {
    return {
      poses: S.latencies.length,
      latency_p50_ms: percentile(S.latencies, 50),
      latency_p99_ms: percentile(S.latencies, 99),
      frames: S.frames.length,
      frame_p50_ms: percentile(S.frames, 50),
      frame_p99_ms: percentile(S.frames, 99),
      draw_p50_ms: percentile(S.work, 50),
      draw_p99_ms: percentile(S.work, 99),
      stale: staleness(),
    };
  },
  reset() { S.latencies = []; S.frames = []; S.work = []; },
};

main().catch((error) => {
  const banner = document.getElementById("banner");
  banner.hidden = false;
  banner.textContent = `The page could not start: ${error.message}`;
});
