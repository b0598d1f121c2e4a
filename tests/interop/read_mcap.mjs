#!/usr/bin/env node
// Print every message of an MCAP file as JSON lines, read by the TypeScript @mcap/core
// (a second, independent MCAP implementation for ident's interop test).
//
// Usage: node read_mcap.mjs [--mode stream|indexed] FILE.mcap
//
//   stream   (default) McapStreamReader over the whole file: every Message record in
//            file order, chunk CRCs validated; fails unless the file ends with a valid
//            footer.
//   indexed  McapIndexedReader: messages found through the summary's chunk and message
//            indexes, in log-time order.
//
// One line per message:
//   {"topic", "schema", "schema_encoding", "message_encoding", "channel_id", "sequence",
//    "log_time", "publish_time", "data_b64", "data_utf8"}
// log_time and publish_time are decimal strings (uint64 ns); data_utf8 is null when the
// bytes are not valid UTF-8. Exit 0 on success, 1 on any read error (message on stderr).

import { open, readFile } from "node:fs/promises";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import decompressLZ4 from "@foxglove/wasm-lz4";
import zstd from "@foxglove/wasm-zstd";

async function decompressHandlers() {
  await Promise.all([zstd.isLoaded, decompressLZ4.isLoaded]);
  return {
    zstd: (buffer, size) => new Uint8Array(zstd.decompress(buffer, Number(size))),
    lz4: (buffer, size) => new Uint8Array(decompressLZ4(buffer, Number(size))),
  };
}

const utf8 = new TextDecoder("utf-8", { fatal: true });

function line(message, channel, schema) {
  let text = null;
  try {
    text = utf8.decode(message.data);
  } catch {
    text = null;
  }
  return JSON.stringify({
    topic: channel.topic,
    schema: schema ? schema.name : "",
    schema_encoding: schema ? schema.encoding : "",
    message_encoding: channel.messageEncoding,
    channel_id: message.channelId,
    sequence: message.sequence,
    log_time: message.logTime.toString(),
    publish_time: message.publishTime.toString(),
    data_b64: Buffer.from(message.data).toString("base64"),
    data_utf8: text,
  });
}

async function readStream(path, out) {
  const reader = new McapStreamReader({
    decompressHandlers: await decompressHandlers(),
    validateCrcs: true,
  });
  reader.append(new Uint8Array(await readFile(path)));
  const schemas = new Map();
  const channels = new Map();
  for (let record; (record = reader.nextRecord()); ) {
    switch (record.type) {
      case "Schema":
        schemas.set(record.id, record);
        break;
      case "Channel":
        channels.set(record.id, record);
        break;
      case "Message": {
        const channel = channels.get(record.channelId);
        if (!channel) {
          throw new Error(`message on unknown channel ${record.channelId}`);
        }
        out.push(line(record, channel, schemas.get(channel.schemaId)));
        break;
      }
      default:
        break;
    }
  }
  if (!reader.done()) {
    throw new Error(`incomplete MCAP file: ${reader.bytesRemaining()} bytes left unparsed`);
  }
}

async function readIndexed(path, out) {
  const handle = await open(path, "r");
  try {
    const readable = {
      size: async () => BigInt((await handle.stat()).size),
      read: async (offset, size) => {
        const buffer = new Uint8Array(Number(size));
        const { bytesRead } = await handle.read(buffer, 0, Number(size), Number(offset));
        if (bytesRead !== Number(size)) {
          throw new Error(`short read at ${offset}: ${bytesRead} of ${size} bytes`);
        }
        return buffer;
      },
    };
    const reader = await McapIndexedReader.Initialize({
      readable,
      decompressHandlers: await decompressHandlers(),
    });
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(message.channelId);
      out.push(line(message, channel, reader.schemasById.get(channel.schemaId)));
    }
  } finally {
    await handle.close();
  }
}

async function main(argv) {
  let mode = "stream";
  const files = [];
  for (let i = 0; i < argv.length; i++) {
    if (argv[i] === "--mode") {
      mode = argv[++i];
    } else {
      files.push(argv[i]);
    }
  }
  if (files.length !== 1 || !["stream", "indexed"].includes(mode)) {
    process.stderr.write("usage: node read_mcap.mjs [--mode stream|indexed] FILE.mcap\n");
    return 2;
  }
  const out = [];
  try {
    await (mode === "stream" ? readStream : readIndexed)(files[0], out);
  } catch (err) {
    process.stderr.write(`read_mcap: ${files[0]}: ${err && err.message ? err.message : err}\n`);
    return 1;
  }
  process.stdout.write(out.length ? out.join("\n") + "\n" : "");
  return 0;
}

process.exitCode = await main(process.argv.slice(2));
