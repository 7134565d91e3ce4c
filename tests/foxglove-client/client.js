// A Foxglove WebSocket client (@foxglove/ws-protocol's FoxgloveClient over
// the `ws` package), as the Foxglove app would connect to `swarm sim
// --foxglove` or `swarm run --foxglove`. Driven by tests/foxglove.rs:
//
//   node client.js URL COUNT [TOPIC...]
//
// Connects to URL (the printed ws:// URL, token included), checks the
// advertised channels, subscribes to /robots and every other TOPIC, and
// exits 0 once COUNT messages have come on /robots and at least one on each
// other topic, printing one JSON line: what it saw. Exits 1, saying why, on
// anything else (an error, a wrong schema, 20 s without getting there).
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, countArg, ...others] = process.argv.slice(2);
const want = Number(countArg);
if (!url || !(want > 0)) {
  console.error("usage: node client.js URL COUNT [TOPIC...]");
  process.exit(2);
}
const topics = ["/robots", ...others];

function fail(why) {
  console.error(`foxglove client: ${why}`);
  process.exit(1);
}
setTimeout(() => fail(`timed out; saw ${JSON.stringify(seen)}`), 20000).unref();

const seen = { subprotocol: null, channels: {}, messages: {}, robotIds: 0, lastTime: {} };
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
ws.on("unexpected-response", (_req, res) => fail(`refused: HTTP ${res.statusCode}`));
ws.on("open", () => (seen.subprotocol = ws.protocol));
const client = new FoxgloveClient({ ws });
const subscriptions = new Map(); // subscription id -> channel
client.on("error", (e) => fail(`error: ${e && e.message ? e.message : e}`));
client.on("close", () => fail(`closed early; saw ${JSON.stringify(seen)}`));
client.on("serverInfo", (info) => (seen.server = info.name));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    seen.channels[ch.topic] = { schemaName: ch.schemaName, encoding: ch.encoding, schemaEncoding: ch.schemaEncoding };
    if (topics.includes(ch.topic)) {
      if (!ch.schema || ch.schema.length === 0) fail(`${ch.topic} has no schema`);
      subscriptions.set(client.subscribe(ch.id), ch);
    }
  }
});
const text = new TextDecoder();
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = subscriptions.get(subscriptionId);
  if (!ch) fail(`a message for subscription ${subscriptionId}, which is none of ours`);
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  if (bytes.length === 0) fail(`an empty message on ${ch.topic}`);
  const t = BigInt(timestamp);
  if (seen.lastTime[ch.topic] !== undefined && t < BigInt(seen.lastTime[ch.topic])) {
    fail(`${ch.topic} went back in time`);
  }
  seen.lastTime[ch.topic] = t.toString();
  if (ch.encoding === "json") JSON.parse(text.decode(bytes));
  // A SceneUpdate of robots names each entity robot/<slot> (protobuf keeps
  // strings as they are).
  if (ch.topic === "/robots" && text.decode(bytes).includes("robot/")) seen.robotIds += 1;
  seen.messages[ch.topic] = (seen.messages[ch.topic] || 0) + 1;
  const done = (seen.messages["/robots"] || 0) >= want && topics.every((tp) => (seen.messages[tp] || 0) > 0);
  if (done) {
    console.log(JSON.stringify(seen));
    process.exit(0);
  }
});
