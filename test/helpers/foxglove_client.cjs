// A third-party Foxglove WebSocket client for the tests (@foxglove/ws-protocol): connect,
// subscribe to every advertised channel, decode every message with its channel's schema
// (@foxglove/rosmsg parses ros2msg, @foxglove/rosmsg2-serialization reads the CDR), and print
// one JSON line per event on stdout: "ready" once subscribed, then the summary on SIGINT or
// after SECONDS.
//
// usage: node foxglove_client.cjs NODE_MODULES URL SECONDS
'use strict';

const path = require('path');
const from = require('module').createRequire(path.join(process.argv[2], 'x.js'));
const { FoxgloveClient } = from('@foxglove/ws-protocol');
const { parse } = from('@foxglove/rosmsg');
const { MessageReader } = from('@foxglove/rosmsg2-serialization');
const WebSocket = from('ws');

const [url, seconds] = [process.argv[3], Number(process.argv[4] || '5')];
const PROTOCOLS = ['foxglove.sdk.v1', FoxgloveClient.SUPPORTED_SUBPROTOCOL];

function plain(value) {
  // typed arrays and bigints as JSON
  return JSON.parse(
    JSON.stringify(value, (_k, v) => {
      if (typeof v === 'bigint') return Number(v);
      if (ArrayBuffer.isView(v)) return Array.from(v);
      return v;
    }),
  );
}

const ws = new WebSocket(url, PROTOCOLS);
const client = new FoxgloveClient({ ws });
const channels = new Map(); // channel id -> {channel, reader}
const subs = new Map(); // subscription id -> channel id
const counts = {};
const errors = {};
const first = {};
const last = {};
const transforms = []; // every transform of /tf and /tf_static: [topic, parent, child, t, q, stamp]
let serverInfo = null;
let readyTimer = null;

function emit(obj, then) {
  process.stdout.write(JSON.stringify(obj) + '\n', then);
}

client.on('serverInfo', (info) => {
  serverInfo = info;
});
client.on('error', (err) => {
  emit({ event: 'error', error: String(err && err.message ? err.message : err) });
});
client.on('advertise', (list) => {
  for (const ch of list) {
    let reader = null;
    try {
      if (ch.encoding !== 'cdr' || ch.schemaEncoding !== 'ros2msg') {
        throw new Error(`unexpected encoding ${ch.encoding}/${ch.schemaEncoding}`);
      }
      reader = new MessageReader(parse(ch.schema, { ros2: true }));
    } catch (err) {
      errors[ch.topic] = `schema: ${err.message}`;
    }
    channels.set(ch.id, { channel: ch, reader });
    subs.set(client.subscribe(ch.id), ch.id);
  }
  // "ready" once the advertisements stopped coming for a moment
  clearTimeout(readyTimer);
  readyTimer = setTimeout(
    () => emit({ event: 'ready', channels: [...channels.values()].map((c) => c.channel.topic) }),
    500,
  );
});
client.on('message', ({ subscriptionId, data }) => {
  const entry = channels.get(subs.get(subscriptionId));
  if (!entry) return;
  const topic = entry.channel.topic;
  counts[topic] = (counts[topic] || 0) + 1;
  if (!entry.reader) return;
  let msg;
  try {
    msg = entry.reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  } catch (err) {
    errors[topic] = `decode: ${err.message}`;
    return;
  }
  if (!(topic in first)) first[topic] = plain(msg);
  last[topic] = msg;
  if (topic === '/tf' || topic === '/tf_static') {
    for (const tr of msg.transforms) {
      const { translation: t, rotation: q } = tr.transform;
      transforms.push([
        topic,
        tr.header.frame_id,
        tr.child_frame_id,
        [t.x, t.y, t.z],
        [q.x, q.y, q.z, q.w],
        tr.header.stamp.sec * 1e9 + tr.header.stamp.nanosec,
      ]);
    }
  }
});
let done = false;
function finish() {
  if (done) return;
  done = true;
  {
    const lastPlain = {};
    for (const [k, v] of Object.entries(last)) lastPlain[k] = plain(v);
    emit({
      event: 'summary',
      protocol: ws.protocol,
      server: serverInfo && { name: serverInfo.name, capabilities: serverInfo.capabilities },
      channels: [...channels.values()].map(({ channel: c }) => ({
        topic: c.topic,
        encoding: c.encoding,
        schemaName: c.schemaName,
        schemaEncoding: c.schemaEncoding,
      })),
      counts,
      errors,
      first,
      last: lastPlain,
      transforms,
    }, () => process.exit(0)); // after the pipe took the whole line
    client.close();
  }
}
ws.on('open', () => setTimeout(finish, seconds * 1000));
process.on('SIGINT', finish);
ws.on('error', (err) => {
  emit({ event: 'error', error: String(err.message || err) });
  process.exit(2);
});
