// A Foxglove WebSocket client built from @foxglove/ws-protocol (and Foxglove's own ROS 2 message
// parser and CDR reader), run by test/test_foxglove.py against a live `delay-rl bringup --foxglove`.
//
//   node client.mjs ws://127.0.0.1:PORT [TIMEOUT_S [OFFER ...]]
//
// Once per OFFER (default: current current), each a new connection after the previous one
// closed: connects offering OFFER's subprotocol names, waits for the channels, subscribes to
// /joint_states, /robot_description and /tf, and decodes the CDR payloads with only the schema
// text the server advertised. Prints one JSON line per session (with the subprotocol the server
// chose), then exits 0; on a timeout or a failed check it prints the reason on stderr and exits 1.
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol; // CommonJS packages: named exports via the default one
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const url = process.argv[2];
const timeoutMs = 1000 * Number(process.argv[3] ?? 20);
// What a viewer offers at the handshake. "ws-protocol": FoxgloveClient's own name, the one the
// protocol spec, the library's examples and Lichtblick before December 2025 offer, alone.
// "current": the SDK's name first, the old one second, as Foxglove and Lichtblick now do.
const OFFERS = {
  "ws-protocol": [FoxgloveClient.SUPPORTED_SUBPROTOCOL],
  current: ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL],
};
const offers = process.argv.length > 4 ? process.argv.slice(4) : ["current", "current"];

function fail(why) {
  console.error(`client: ${why}`);
  process.exit(1);
}

function session(number, offer) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(url, OFFERS[offer]);
    const client = new FoxgloveClient({ ws });
    const subscriptions = new Map(); // subscription id -> {channel, reader}
    const seen = { session: number, offer, channels: {}, joint_states: 0, tf: 0 };
    const timer = setTimeout(
      () => reject(new Error(`session ${number}: timed out; got ${JSON.stringify(seen)}`)),
      timeoutMs);
    client.on("error", (err) => reject(new Error(`session ${number}: ${err?.message ?? err}`)));
    client.on("open", () => { seen.subprotocol = ws.protocol; });
    client.on("advertise", (channels) => {
      for (const ch of channels) {
        seen.channels[ch.topic] = [ch.schemaName, ch.schemaEncoding ?? "", ch.encoding];
        if (!["/joint_states", "/robot_description", "/tf"].includes(ch.topic)) continue;
        let reader = null;
        if (ch.encoding === "cdr") {
          if (ch.schemaEncoding !== "ros2msg") {
            reject(new Error(`${ch.topic}: schema encoding ${ch.schemaEncoding}, not ros2msg`));
            return;
          }
          reader = new MessageReader(parse(ch.schema, { ros2: true }));
        }
        subscriptions.set(client.subscribe(ch.id), { channel: ch, reader });
      }
    });
    client.on("message", ({ subscriptionId, data }) => {
      const sub = subscriptions.get(subscriptionId);
      if (!sub) return;
      const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      if (sub.channel.topic === "/joint_states") {
        const msg = sub.reader.readMessage(bytes);
        seen.joint_states += 1;
        seen.joint_names = msg.name;
        seen.position = Array.from(msg.position);
        seen.stamp = msg.header.stamp;
      } else if (sub.channel.topic === "/robot_description") {
        const msg = sub.reader.readMessage(bytes);
        seen.robot_description_chars = msg.data.length;
        seen.robot_name = /<robot\s+name="([^"]+)"/.exec(msg.data)?.[1] ?? null;
      } else {
        seen.tf += 1;
      }
      if (seen.joint_states >= 5 && seen.robot_name && seen.tf >= 1) {
        clearTimeout(timer);
        client.close();
        resolve(seen);
      }
    });
  });
}

if (!url) fail("usage: node client.mjs ws://HOST:PORT [TIMEOUT_S [OFFER ...]]");
const unknown = offers.filter((o) => !(o in OFFERS));
if (unknown.length) fail(`unknown offer ${unknown}; one of ${Object.keys(OFFERS)}`);
try {
  for (const [i, offer] of offers.entries()) {
    console.log(JSON.stringify(await session(i + 1, offer)));
  }
} catch (err) {
  fail(err.message);
}
process.exit(0);
