// A Foxglove WebSocket viewer written with @foxglove/ws-protocol's FoxgloveClient, as shipped:
// it offers the subprotocol FoxgloveClient.SUPPORTED_SUBPROTOCOL ("foxglove.websocket.v1").
// Usage: node ws_client.js ws://127.0.0.1:PORT COUNT
// Subscribes to /world_state, prints one JSON line (the advertised topics, the subprotocol the
// server chose, and the first and last of COUNT decoded states) and exits 0; exits 1 on an
// error or after 60 s.
"use strict";
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");

const [url, countText] = process.argv.slice(2);
const count = Number(countText || "3");
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const topics = new Set();
const states = [];
let subscribed = false;
const timer = setTimeout(() => fail(new Error(`timeout: ${states.length} states`)), 60000);

function fail(err) {
  console.error(`ws_client: ${err && err.message ? err.message : err}`);
  process.exit(1);
}

client.on("error", fail);
ws.on("unexpected-response", (_req, res) => fail(new Error(`HTTP ${res.statusCode}`)));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    topics.add(ch.topic);
    if (ch.topic === "/world_state" && !subscribed) {
      subscribed = true;
      client.subscribe(ch.id);
    }
  }
});
client.on("message", ({ data }) => {
  states.push(JSON.parse(new TextDecoder().decode(data)));
  if (states.length >= count) {
    clearTimeout(timer);
    console.log(JSON.stringify({ protocol: ws.protocol, topics: [...topics].sort(),
                                 first: states[0], last: states[states.length - 1] }));
    client.close();
    process.exit(0);
  }
});
