#!/usr/bin/env node
// Print the channels of an MCAP file with their schemas, read by the TypeScript
// @mcap/core (McapIndexedReader), as one JSON document (for ident's --annotate test).
//
// Usage: node annotate_check.mjs FILE.mcap
//
// Output: {"profile", "channels": [{"id", "topic", "message_encoding", "schema_name",
//          "schema_encoding", "schema_data"}], "message_counts": {topic: n}}
// schema_data is the schema's bytes as UTF-8 text (null without a schema).
// Exit 0 on success, 1 on any read error (message on stderr).

import { open } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import decompressLZ4 from "@foxglove/wasm-lz4";
import zstd from "@foxglove/wasm-zstd";

async function main(argv) {
  if (argv.length !== 1) {
    process.stderr.write("usage: node annotate_check.mjs FILE.mcap\n");
    return 2;
  }
  const path = argv[0];
  await Promise.all([zstd.isLoaded, decompressLZ4.isLoaded]);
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
      decompressHandlers: {
        zstd: (buffer, size) => new Uint8Array(zstd.decompress(buffer, Number(size))),
        lz4: (buffer, size) => new Uint8Array(decompressLZ4(buffer, Number(size))),
      },
    });
    const utf8 = new TextDecoder("utf-8", { fatal: true });
    const channels = [];
    for (const channel of reader.channelsById.values()) {
      const schema = reader.schemasById.get(channel.schemaId);
      channels.push({
        id: channel.id,
        topic: channel.topic,
        message_encoding: channel.messageEncoding,
        schema_name: schema ? schema.name : null,
        schema_encoding: schema ? schema.encoding : null,
        schema_data: schema ? utf8.decode(schema.data) : null,
      });
    }
    const counts = {};
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const topic = reader.channelsById.get(message.channelId).topic;
      counts[topic] = (counts[topic] || 0) + 1;
    }
    process.stdout.write(
      JSON.stringify({ profile: reader.header.profile, channels, message_counts: counts }) + "\n",
    );
    return 0;
  } catch (err) {
    process.stderr.write(`annotate_check: ${path}: ${err && err.message ? err.message : err}\n`);
    return 1;
  } finally {
    await handle.close();
  }
}

process.exitCode = await main(process.argv.slice(2));
