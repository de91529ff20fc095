// Independent decoder of a trial file: @mcap/core's seeking reader (summary and indexes) and
// @foxglove/rosmsg2-serialization, what Foxglove itself uses. Prints one JSON document:
// per topic the schema, message count and how many decoded, plus a few decoded values the test checks.
//   node decode.mjs FILE.mcap
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { decompress } from "fzstd";

const path = process.argv[2];
const handle = await open(path, "r");
const size = (await handle.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buffer = new Uint8Array(Number(length));
    await handle.read(buffer, 0, Number(length), Number(offset));
    return buffer;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (data, decompressedSize) => decompress(data, new Uint8Array(Number(decompressedSize))) },
});
const readers = new Map();
const topics = {};
const samples = { tf_static: [], rosout: [], images: {}, compressed: {}, markers: {}, stamps_match_log_time: true };
let first = null, last = null;
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  const schema = reader.schemasById.get(channel.schemaId);
  const entry = (topics[channel.topic] ??= { schema: schema?.name ?? "", encoding: channel.messageEncoding, count: 0, decoded: 0 });
  entry.count += 1;
  first ??= message.logTime; last = message.logTime;
  let decoded;
  if (channel.messageEncoding === "cdr") {
    if (!readers.has(schema.id)) readers.set(schema.id, new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true })));
    decoded = readers.get(schema.id).readMessage(message.data);
  } else if (channel.messageEncoding === "json") {
    decoded = JSON.parse(new TextDecoder().decode(message.data));
  } else {
    continue;
  }
  entry.decoded += 1;
  const header = decoded.header ?? decoded.transforms?.[0]?.header ?? decoded.markers?.[0]?.header;
  if (header && channel.messageEncoding === "cdr") {
    const stampNs = BigInt(header.stamp.sec) * 1000000000n + BigInt(header.stamp.nanosec);
    if (stampNs !== message.logTime) samples.stamps_match_log_time = false;
  }
  if (channel.topic === "/tf_static") {
    for (const t of decoded.transforms) samples.tf_static.push({ parent: t.header.frame_id, child: t.child_frame_id, translation: t.transform.translation, rotation: t.transform.rotation });
  } else if (schema?.name === "rcl_interfaces/msg/Log") {
    samples.rosout.push({ level: decoded.level, name: decoded.name, msg: decoded.msg.slice(0, 200) });
  } else if (schema?.name === "sensor_msgs/msg/Image") {
    samples.images[channel.topic] = { encoding: decoded.encoding, width: decoded.width, height: decoded.height, step: decoded.step, bytes: decoded.data.length, frame_id: decoded.header.frame_id };
  } else if (schema?.name === "sensor_msgs/msg/CompressedImage") {
    const s = (samples.compressed[channel.topic] ??= { format: decoded.format, frame_id: decoded.header.frame_id, count: 0, bytes: 0, whole_jpegs: 0 });
    const d = decoded.data, n = d.length;
    s.count += 1; s.bytes += n;
    if (n > 4 && d[0] === 0xff && d[1] === 0xd8 && d[n - 2] === 0xff && d[n - 1] === 0xd9) s.whole_jpegs += 1;  // SOI ... EOI
  } else if (schema?.name === "visualization_msgs/msg/MarkerArray") {
    const s = (samples.markers[channel.topic] ??= { namespaces: [], types: [], count: 0 });
    s.count += 1;
    for (const m of decoded.markers) {
      if (!s.namespaces.includes(m.ns)) s.namespaces.push(m.ns);
      if (!s.types.includes(m.type)) s.types.push(m.type);
    }
  }
}
await handle.close();
console.log(JSON.stringify({ topics, samples, first_log_time_ns: String(first), last_log_time_ns: String(last),
                             summary_message_count: String(reader.statistics?.messageCount ?? -1) }));
