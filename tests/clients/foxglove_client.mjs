// Foxglove's own WebSocket client (@foxglove/ws-protocol, over the `ws` socket its examples use) and Foxglove's own
// ROS 2 CDR decoder (@foxglove/rosmsg + @foxglove/rosmsg2-serialization), as the Foxglove app uses them: connect to
// URL, subscribe to every advertised channel whose topic starts with one of PREFIXES, decode each message with the
// schema the server advertised, and write one JSON line per message to OUT: {topic, logTime (ns, a string),
// message}. Stops when the server closes the connection, or after TIMEOUT_S. The last line of OUT is a summary:
// {summary: {serverInfo, channels, statuses, errors, counts}}.
//
//   node foxglove_client.mjs URL OUT TIMEOUT_S PREFIX...
import { writeFileSync, appendFileSync } from "node:fs";

import wsProtocol from "@foxglove/ws-protocol"; // CommonJS packages: their exports through the default
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const [url, out, timeoutS, ...prefixes] = process.argv.slice(2);
writeFileSync(out, "");

const summary = { serverInfo: null, channels: [], statuses: [], errors: [], counts: {} };
const readers = new Map(); // subscription id -> {topic, reader}
const lines = [];
// typed arrays (a covariance is a Float64Array) as JSON arrays; JSON numbers keep every float64 bit
const plain = (key, value) => (ArrayBuffer.isView(value) ? Array.from(value) : value);

function flush() {
  if (lines.length) {
    appendFileSync(out, lines.join("\n") + "\n");
    lines.length = 0;
  }
}

let done = false;
function finish(code) {
  if (done) return;
  done = true;
  flush();
  appendFileSync(out, JSON.stringify({ summary }) + "\n");
  process.stderr.write(`foxglove client: ${JSON.stringify(summary.counts)}\n`);
  process.exit(code);
}

const client = new FoxgloveClient({
  ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]),
});
client.on("open", () => process.stderr.write(`foxglove client: connected to ${url}\n`));
client.on("serverInfo", (info) => {
  summary.serverInfo = { name: info.name, capabilities: info.capabilities };
});
client.on("status", (status) => summary.statuses.push(status));
client.on("error", (err) => summary.errors.push(String(err?.message ?? err)));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    summary.channels.push({ topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName,
      schemaEncoding: ch.schemaEncoding });
    if (!prefixes.some((p) => ch.topic.startsWith(p))) continue;
    if (ch.encoding !== "cdr" || ch.schemaEncoding !== "ros2msg") {
      summary.errors.push(`${ch.topic}: encoding ${ch.encoding}, schema ${ch.schemaEncoding}: not ROS 2 CDR`);
      continue;
    }
    const reader = new MessageReader(parse(ch.schema, { ros2: true }));
    readers.set(client.subscribe(ch.id), { topic: ch.topic, reader });
  }
  process.stderr.write(`foxglove client: subscribed to ${readers.size} channels\n`);
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const sub = readers.get(subscriptionId);
  if (!sub) {
    summary.errors.push(`a message for subscription ${subscriptionId}, which this client never made`);
    return;
  }
  let message;
  try {
    message = sub.reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  } catch (err) {
    summary.errors.push(`${sub.topic}: cannot decode: ${err.message}`);
    return;
  }
  summary.counts[sub.topic] = (summary.counts[sub.topic] ?? 0) + 1;
  lines.push(JSON.stringify({ topic: sub.topic, logTime: timestamp.toString(), message }, plain));
  if (lines.length >= 500) flush();
});
client.on("close", () => finish(0));
setTimeout(() => {
  summary.errors.push(`no close from the server within ${timeoutS} s`);
  finish(2);
}, Number(timeoutS) * 1000);
