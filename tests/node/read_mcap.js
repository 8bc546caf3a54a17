// Reads an MCAP file with the official TypeScript reader, @mcap/core, twice: the stream reader
// (every record, CRCs checked) and the indexed reader (summary, indexes, every message).
// Prints one JSON line: per-topic message counts, schema names, metadata names, log time range
// and the JSON messages that parse; exits 1, naming the error, on anything the reader refuses.
"use strict";
const fs = require("fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const fzstd = require("fzstd");

const decompressHandlers = {
  zstd: (data, size) => {
    const out = fzstd.decompress(data, new Uint8Array(Number(size)));
    return out;
  },
};

class FileReadable {
  constructor(buf) { this.buf = buf; }
  async size() { return BigInt(this.buf.length); }
  async read(offset, length) {
    const o = Number(offset);
    return new Uint8Array(this.buf.buffer, this.buf.byteOffset + o, Number(length));
  }
}

async function main() {
  const buf = fs.readFileSync(process.argv[2]);
  const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  stream.append(new Uint8Array(buf));
  let streamed = 0;
  let footer = false;
  for (let rec; (rec = stream.nextRecord()); ) {
    if (rec.type === "Message") streamed += 1;
    if (rec.type === "Footer") footer = true;
  }
  if (!stream.done() || !footer) throw new Error("stream reader: file does not end in a footer");
  const reader = await McapIndexedReader.Initialize({
    readable: new FileReadable(buf), decompressHandlers });
  const topics = {};
  const sequences = {};
  let jsonOk = 0;
  const decoder = new TextDecoder();
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const ch = reader.channelsById.get(msg.channelId);
    topics[ch.topic] = (topics[ch.topic] || 0) + 1;
    (sequences[ch.topic] = sequences[ch.topic] || []).push(msg.sequence);
    if (ch.messageEncoding === "json") {
      JSON.parse(decoder.decode(msg.data));
      jsonOk += 1;
    }
  }
  const indexed = Object.values(topics).reduce((a, b) => a + b, 0);
  if (indexed !== streamed) throw new Error(`indexed ${indexed} messages, streamed ${streamed}`);
  const gaps = {};
  for (const [topic, seqs] of Object.entries(sequences)) {
    seqs.sort((a, b) => a - b);
    gaps[topic] = seqs.filter((s, i) => s !== i).length;
  }
  const metadata = [];
  for await (const m of reader.readMetadata()) metadata.push(m.name);
  const stats = reader.statistics;
  console.log(JSON.stringify({
    messages: indexed, topics, gaps, json_ok: jsonOk, metadata,
    schemas: [...reader.schemasById.values()].map((s) => s.name),
    start: stats ? stats.messageStartTime.toString() : null,
    end: stats ? stats.messageEndTime.toString() : null,
  }));
}

main().catch((err) => { console.error(`read_mcap: ${err && err.stack ? err.stack : err}`); process.exit(1); });
