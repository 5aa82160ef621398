// Read ss2d archives the way Foxglove does - @mcap/core's stream reader (every record, chunk
// CRCs checked) and indexed reader (summary, chunk indexes, what seeking uses), zstd chunks,
// protobuf schema records turned into types with protobufjs' Root.fromDescriptor - and check
// what the 3D panel needs from /scene and /field, and that the world topics decode. Exits 0
// when everything holds; prints a JSON line per file. Not part of the test suite (it needs
// node and npm); docs/operations.md says when it was last run and what it found.
//
//   cd tools/foxglove-check && npm install && node check.mjs ARCHIVE.mcap [...]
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
    if (schema.encoding !== "protobuf") fail(`schema ${schema.name}: encoding ${schema.encoding}`);
    const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
    types.set(id, root.lookupType(schema.name));
  }
  const topics = new Map([...reader.channelsById.values()].map((c) => [c.id, c]));
  const counts = {};
  let sceneChecked = 0;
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
    } else {
      if (msg.x.length !== 23 || msg.cycle === undefined) fail(`${ch.topic}: ${msg.x.length} objects`);
    }
  }
  const stats = reader.statistics;
  for (const [id, n] of stats.channelMessageCounts) {
    if (counts[topics.get(id).topic] !== Number(n)) fail(`count of ${topics.get(id).topic}`);
  }
  const ball = lastScene?.entities[1].spheres[0];
  return { path, records, chunks: reader.chunkIndexes.length, counts, sceneChecked,
           lastAccurateBall: ball && { x: ball.pose.position.x, y: ball.pose.position.y, color: ball.color } };
}

for (const p of process.argv.slice(2)) console.log(JSON.stringify(await check(p)));
