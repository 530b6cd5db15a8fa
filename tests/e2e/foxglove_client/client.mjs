// Foxglove's own WebSocket client (@foxglove/ws-protocol) against `wavetele view`, for tests/e2e/test_live_view.py.
//
//   node client.mjs URL DEADLINE_S OUT.json
//
// Waits for the server (until DEADLINE_S), connects, lists the channels the server advertises, subscribes to
// every one, decodes each message with its channel's encoding (json) and checks it against the channel's
// advertised JSON Schema (Ajv, draft 2020-12: the dialect the schemas declare). It collects until the server
// closes the connection (or DEADLINE_S) and writes one JSON document to OUT.json: the subprotocol agreed, the
// server's info, the channels, every decoded message (topic, timestamp, value) and every schema error.
//
// The subprotocol: ws-protocol's FoxgloveClient.SUPPORTED_SUBPROTOCOL is "foxglove.websocket.v1", but the
// server of foxglove-sdk (rust/foxglove/src/websocket/handshake.rs, SUBPROTOCOL) accepts only
// "foxglove.sdk.v1" and answers anything else with HTTP 400; the messages are the same v1 protocol
// (docs/spec.md of foxglove/ws-protocol). So the client first tries the package's own default, records
// what the server said, and then offers "foxglove.sdk.v1", as Foxglove's app does.
import wsProtocol from "@foxglove/ws-protocol"; // CommonJS: its exports come as the default
import Ajv2020Module from "ajv/dist/2020.js";
import { writeFileSync } from "node:fs";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const Ajv2020 = Ajv2020Module.default ?? Ajv2020Module;

const [url, deadlineArg, outPath] = process.argv.slice(2);
const deadline = Date.now() + Number(deadlineArg ?? 30) * 1000;
const SDK_SUBPROTOCOL = "foxglove.sdk.v1";
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// what the server answers the package's own default subprotocol (a bare socket: nothing else is sent)
function answer(protocol) {
  return new Promise((resolve) => {
    const ws = new WebSocket(url, [protocol]);
    ws.once("open", () => {
      ws.close();
      resolve("accepted");
    });
    ws.once("unexpected-response", (_req, res) => {
      resolve(`HTTP ${res.statusCode}`);
      ws.terminate();
    });
    ws.once("error", (err) => resolve(`error ${err.code ?? err.message}`));
  });
}

let legacy;
while (Date.now() < deadline) {
  legacy = await answer(FoxgloveClient.SUPPORTED_SUBPROTOCOL);
  if (!legacy.startsWith("error")) break;
  await sleep(200); // not listening yet: the run is still starting its processes
}

const ajv = new Ajv2020({ allErrors: true });
const decoder = new TextDecoder();
const result = {
  subprotocol: null,
  legacy_subprotocol: { offered: FoxgloveClient.SUPPORTED_SUBPROTOCOL, answer: legacy ?? "deadline" },
  server: null,
  channels: [],
  messages: [],
  errors: [],
  closed: null,
};
let finished = false;
function finish(why) {
  if (finished) return;
  finished = true;
  result.closed = why;
  writeFileSync(outPath, JSON.stringify(result)); // a file, not stdout: exit() would cut a pipe's pending writes
  process.exit(0);
}

// FoxgloveClient takes a WebSocket that is still connecting (its IWebSocket), so it hears the server's first
// messages (serverInfo, the advertisements); `ws` is Node's WebSocket, as the package's own examples use
const ws = new WebSocket(url, [SDK_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const bySubscription = new Map(); // subscription id → { channel, validate }

client.on("open", () => {
  result.subprotocol = ws.protocol;
});
client.on("serverInfo", (info) => {
  result.server = { name: info.name, capabilities: info.capabilities, supportedEncodings: info.supportedEncodings ?? [] };
});
client.on("advertise", (channels) => {
  for (const ch of channels) {
    result.channels.push({ id: ch.id, topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName, schemaEncoding: ch.schemaEncoding });
    let validate = null;
    try {
      if (ch.schemaEncoding !== "jsonschema") throw new Error(`schema encoding ${ch.schemaEncoding}`);
      validate = ajv.compile(JSON.parse(ch.schema));
    } catch (err) {
      result.errors.push({ topic: ch.topic, error: `schema: ${err.message}` });
    }
    bySubscription.set(client.subscribe(ch.id), { channel: ch, validate });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const sub = bySubscription.get(subscriptionId);
  if (!sub) return;
  const { channel, validate } = sub;
  let value;
  try {
    if (channel.encoding !== "json") throw new Error(`encoding ${channel.encoding}`);
    value = JSON.parse(decoder.decode(data));
  } catch (err) {
    result.errors.push({ topic: channel.topic, error: `decode: ${err.message}` });
    return;
  }
  if (validate && !validate(value)) {
    result.errors.push({ topic: channel.topic, error: ajv.errorsText(validate.errors) });
  }
  result.messages.push({ topic: channel.topic, timestamp: timestamp.toString(), value });
});
client.on("error", (err) => result.errors.push({ topic: null, error: `client: ${err.message}` }));
// the run's end stops the view, which closes the connection: everything it sent has been heard
client.on("close", (event) => finish(`server closed (${event?.code ?? "?"})`));
setTimeout(() => finish("deadline"), Math.max(0, deadline - Date.now()));
