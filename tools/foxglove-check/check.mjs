// Read ss2d archives and predictions files the way Foxglove does - @mcap/core's stream reader
// (every record, chunk CRCs checked) and indexed reader (summary, chunk indexes, what seeking
// uses), zstd chunks, protobuf schema records turned into types with protobufjs'
// Root.fromDescriptor, JSON messages against their channel's JSON schema's fields - and check
// what the 3D panel needs from /scene, /field and /scene/<model>, what the Plot panel needs
// from /errors/<model>, and that the world topics (/noisy, /accurate, /denoised/<model>)
// decode. With --layout FILE, also check that every topic the layout names (3D topics, Plot
// paths, Raw Messages path; MODEL in the repository's template,
// docs/foxglove/ss2d-layout.template.json, stands for the model of each predictions file given;
// a layout ss2d wrote, predictions/model_id=RUN/foxglove-layout.json, names it) is a topic of
// the files. Exits 0 when everything holds; prints a
// JSON line per file. Not part of the test suite (it needs node and npm); docs/operations.md
// says when it was last run and what it found.
//
//   cd tools/foxglove-check && npm install && node check.mjs ARCHIVE.mcap [PREDICTIONS.mcap ...] [--layout LAYOUT.json]
import { readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";
import { decompress } from "fzstd";

const decompressHandlers = { zstd: (buf, size) => decompress(buf, new Uint8Array(Number(size))) };

let failures = 0;
function fail(msg) {
  if (failures++ < 5) console.error("FAIL: " + msg);
  process.exitCode = 1;
}

async function check(path) {
  const bytes = new Uint8Array(await readFile(path));
  // 1. every record, linearly, with chunk CRCs validated
  const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  stream.append(bytes);
  let records = 0;
  for (let r; (r = stream.nextRecord()); ) records++;
  if (!stream.done()) fail(`${path}: stream reader did not reach the end`);
  // 2. the indexed reader (what Foxglove uses for seeking)
  const readable = {
    size: async () => BigInt(bytes.length),
    read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const types = new Map();
  for (const [id, schema] of reader.schemasById) {
    if (schema.encoding === "protobuf") {
      const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
      types.set(id, root.lookupType(schema.name));
    } else if (schema.encoding === "jsonschema") {
      const js = JSON.parse(new TextDecoder().decode(schema.data));
      if (js.type !== "object" || !js.properties) fail(`schema ${schema.name}: not an object schema`);
      const keys = Object.keys(js.properties);
      types.set(id, { decode: (data) => {
        const msg = JSON.parse(new TextDecoder().decode(data));
        for (const k of keys) if (!(k in msg)) fail(`${schema.name}: message without ${k}`);
        return msg;
      } });
    } else fail(`schema ${schema.name}: encoding ${schema.encoding}`);
  }
  const topics = new Map([...reader.channelsById.values()].map((c) => [c.id, c]));
  const counts = {};
  let sceneChecked = 0, errorsChecked = 0, lines = 0, forgotten_ = 0;
  let lastScene = null;
  for await (const m of reader.readMessages()) {
    const ch = topics.get(m.channelId);
    counts[ch.topic] = (counts[ch.topic] ?? 0) + 1;
    const msg = types.get(ch.schemaId).decode(m.data);
    if (ch.topic === "/scene") {
      if (msg.entities.length !== 2) fail(`/scene at ${m.logTime}: ${msg.entities.length} entities`);
      for (const e of msg.entities) {
        const t = BigInt(e.timestamp.seconds.toString()) * 1000000000n + BigInt(e.timestamp.nanos);
        if (t !== m.logTime) fail(`/scene ${e.id}: timestamp ${t} != log time ${m.logTime}`);
        if (e.frame_id !== "pitch") fail(`/scene ${e.id}: frame ${e.frame_id}`);
        if (e.spheres.length !== 23) fail(`/scene ${e.id}: ${e.spheres.length} spheres`);
        for (const s of e.spheres) {
          const o = s.pose.orientation;
          if (o.w !== 1 || (o.x ?? 0) !== 0) fail(`/scene ${e.id}: orientation ${JSON.stringify(o)}`);
          if (!(s.size.x > 0) || !(s.color.a >= 0 && s.color.a <= 1)) fail(`/scene ${e.id}: size/colour ${JSON.stringify(s)}`);
          if (!Number.isFinite(s.pose.position.x) || !Number.isFinite(s.pose.position.y)) fail("position");
        }
      }
      sceneChecked++;
      lastScene = msg;
    } else if (ch.topic === "/field") {
      const e = msg.entities[0];
      if (e.id !== "field" || e.lines.length !== 10 || e.texts.length !== 2) fail("/field content");
    } else if (ch.topic.startsWith("/scene/")) {
      // predictions: one entity per opponent; a forgotten one (no pos_count) has the estimate only
      if (msg.entities.length !== 11) fail(`${ch.topic} at ${m.logTime}: ${msg.entities.length} entities`);
      for (const e of msg.entities) {
        const t = BigInt(e.timestamp.seconds.toString()) * 1000000000n + BigInt(e.timestamp.nanos);
        if (t !== m.logTime) fail(`${ch.topic} ${e.id}: timestamp ${t} != log time ${m.logTime}`);
        if (e.frame_id !== "pitch") fail(`${ch.topic} ${e.id}: frame ${e.frame_id}`);
        const pc = e.metadata.find((kv) => kv.key === "pos_count");
        const forgotten = !pc || pc.value === "";
        if (forgotten ? (e.spheres.length !== 1 || e.lines.length || e.cubes.length)
                      : (e.cubes.length !== 1 || e.lines.length !== 1)) fail(`${ch.topic} ${e.id}: primitives`);
        for (const l of e.lines) {
          if (l.points.length !== 2 || !(l.color.r >= 0 && l.color.r <= 1 && l.color.g >= 0 && l.color.g <= 1))
            fail(`${ch.topic} ${e.id}: line`);
          lines++;
        }
        if (forgotten) forgotten_++;
      }
      sceneChecked++;
    } else if (ch.topic.startsWith("/errors/")) {
      if (msg.opponents.length !== 11) fail(`${ch.topic}: ${msg.opponents.length} opponents`);
      for (const o of msg.opponents) if (!(o.error_m === null || o.error_m >= 0)) fail(`${ch.topic}: error ${o.error_m}`);
      errorsChecked++;
    } else {
      if (msg.x.length !== 23 || msg.cycle === undefined) fail(`${ch.topic}: ${msg.x.length} objects`);
    }
  }
  const stats = reader.statistics;
  for (const [id, n] of stats.channelMessageCounts) {
    if (counts[topics.get(id).topic] !== Number(n)) fail(`count of ${topics.get(id).topic}`);
  }
  const ball = lastScene?.entities[1].spheres[0];
  const meta = {};
  for await (const r of reader.readMetadata()) meta[r.name] = Object.fromEntries(r.metadata);
  return { path, records, chunks: reader.chunkIndexes.length, counts, sceneChecked, errorsChecked, lines,
           forgotten: forgotten_, model: meta["ss2d.predictions"]?.model_id,
           lastAccurateBall: ball && { x: ball.pose.position.x, y: ball.pose.position.y, color: ball.color } };
}

// the topics a layout names: 3D panel topics, Plot paths' and Raw Messages' topics (a message
// path is the topic up to the first "." outside it)
function layoutTopics(layout) {
  const out = new Set();
  const topicOf = (path) => path.split(".")[0];
  for (const [id, cfg] of Object.entries(layout.configById ?? {})) {
    if (id.startsWith("3D!")) for (const t of Object.keys(cfg.topics ?? {})) out.add(t);
    else if (id.startsWith("Plot!")) for (const p of cfg.paths ?? []) out.add(topicOf(p.value));
    else if (id.startsWith("RawMessages!")) {
      out.add(topicOf(cfg.topicPath));
      if (cfg.diffTopicPath) out.add(topicOf(cfg.diffTopicPath));
    }
  }
  return out;
}

const args = process.argv.slice(2);
const at = args.indexOf("--layout");
const layoutPath = at >= 0 ? args.splice(at, 2)[1] : null;
const results = [];
for (const p of args) {
  const r = await check(p);
  results.push(r);
  console.log(JSON.stringify(r));
}
if (layoutPath) {
  const text = await readFile(layoutPath, "utf8");
  const have = new Set(results.flatMap((r) => Object.keys(r.counts)));
  const models = results.map((r) => r.model).filter(Boolean);
  if (!models.length && text.includes("/MODEL")) fail("the layout names MODEL topics and no predictions file was given");
  const named = new Set();
  for (const model of models.length ? models : [null]) {
    const layout = JSON.parse(model ? text.replaceAll("/MODEL", "/" + model) : text);
    for (const t of layoutTopics(layout)) named.add(t);
  }
  const missing = [...named].filter((t) => !have.has(t));
  for (const t of missing) fail(`layout ${layoutPath}: topic ${t} is in none of the files`);
  console.log(JSON.stringify({ layout: layoutPath, topics: [...named], missing }));
}
