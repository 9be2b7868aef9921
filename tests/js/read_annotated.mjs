// Reads an annotated MCAP as Foxglove does: @mcap/core's indexed reader (zstd chunks through fzstd),
// the schema text parsed by @foxglove/rosmsg, the messages decoded by @foxglove/rosmsg2-serialization
// (CDR) or @foxglove/rosmsg-serialization (ROS 1). Prints JSON: the /tf_static and /tf transforms,
// the /collision/markers markers, the channels with their metadata, and any decoding problem.
//
// Usage: node read_annotated.mjs FILE.mcap
import { open } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader as Ros1Reader } from "@foxglove/rosmsg-serialization";
import { MessageReader as Ros2Reader } from "@foxglove/rosmsg2-serialization";
import { decompress } from "fzstd";

const TOPICS = ["/tf", "/tf_static", "/collision/markers", "/collision/events"];

async function main(path) {
  const fh = await open(path, "r");
  const size = BigInt((await fh.stat()).size);
  const readable = {
    size: async () => size,
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await fh.read(buf, 0, buf.length, Number(offset));
      return buf;
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (data, _size) => decompress(data) },
  });
  const readers = new Map();
  const channels = [];
  for (const ch of reader.channelsById.values()) {
    const schema = reader.schemasById.get(ch.schemaId);
    channels.push({
      id: ch.id,
      topic: ch.topic,
      encoding: ch.messageEncoding,
      schema: schema?.name ?? "",
      metadata: Object.fromEntries(ch.metadata),
    });
    if (!TOPICS.includes(ch.topic) || schema == undefined) continue;
    const text = new TextDecoder().decode(schema.data);
    const ros2 = ch.messageEncoding === "cdr";
    const defs = parse(text, { ros2 });
    readers.set(ch.id, ros2 ? new Ros2Reader(defs) : new Ros1Reader(defs));
  }
  const out = { channels, static: [], tf: [], markers: [], events: [], problems: [] };
  for await (const msg of reader.readMessages({ topics: TOPICS, validateCrcs: true })) {
    const ch = reader.channelsById.get(msg.channelId);
    const r = readers.get(msg.channelId);
    const m = r.readMessage(msg.data);
    if (typeof r.lastReadHadTrailingBytes === "function" && r.lastReadHadTrailingBytes()) {
      out.problems.push(`${ch.topic}: trailing bytes after a message`);
    }
    if (ch.topic === "/tf" || ch.topic === "/tf_static") {
      for (const tr of m.transforms) {
        const st = tr.header.stamp;
        const t = tr.transform.translation;
        const q = tr.transform.rotation;
        (ch.topic === "/tf" ? out.tf : out.static).push({
          channel: ch.id,
          parent: tr.header.frame_id,
          child: tr.child_frame_id,
          sec: st.sec,
          nsec: st.nanosec ?? st.nsec,
          t: [t.x, t.y, t.z],
          q: [q.x, q.y, q.z, q.w],
        });
      }
    } else if (ch.topic === "/collision/markers") {
      for (const mk of m.markers) {
        out.markers.push({
          log_time: msg.logTime.toString(),
          ns: mk.ns,
          id: mk.id,
          type: mk.type,
          action: mk.action,
          frame_id: mk.header.frame_id,
          frame_locked: mk.frame_locked,
          text: mk.text,
          position: [mk.pose.position.x, mk.pose.position.y, mk.pose.position.z],
          points: mk.points.map((p) => [p.x, p.y, p.z]),
        });
      }
    } else {
      out.events.push({ event: m.event, link: m.link, frame: m.frame });
    }
  }
  await fh.close();
  process.stdout.write(JSON.stringify(out));
}

main(process.argv[2]).catch((err) => {
  process.stderr.write(`read_annotated.mjs: ${err?.stack ?? err}\n`);
  process.exit(1);
});
