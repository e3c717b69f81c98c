#!/usr/bin/env node
// Independent check of a microcell log with Foxglove's own TypeScript MCAP reader.
//
// Reads FILE.mcap as an indexed file (McapIndexedReader over a file handle), validates every
// message against its channel's JSON schema (ajv, draft-07), and prints one JSON summary:
//   {file, indexed, messages, invalid, per_topic, invalid_per_topic, errors, ...}
// A file that does not open as an indexed MCAP (e.g. a crashed run) is read with the streaming
// reader instead and reported with "indexed": false.
// Exit status: 0 if indexed and every message valid, 1 otherwise, 2 on bad usage.
//
// Usage: node check.mjs FILE.mcap   (after `npm install` in a copy of this folder, see README.md)

import { open } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import Ajv from "ajv";
import { decompress as zstdDecompress } from "fzstd";

const MAX_ERRORS_SHOWN = 10;

const decompressHandlers = {
  zstd: (data, size) => zstdDecompress(data, new Uint8Array(Number(size))),
  "": (data) => data,
};

/** An IReadable over a file handle: the reader asks for byte ranges, we read only those. */
function fileReadable(handle, size) {
  return {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buffer = new Uint8Array(Number(length));
      const { bytesRead } = await handle.read(buffer, 0, buffer.length, Number(offset));
      if (bytesRead !== buffer.length) {
        throw new Error(`short read at ${offset}: ${bytesRead} of ${length} bytes`);
      }
      return buffer;
    },
  };
}

class Checker {
  constructor() {
    // strict: false, because Foxglove's schemas carry annotations (contentEncoding...) ajv's strict mode refuses
    this.ajv = new Ajv({ strict: false, allErrors: false });
    this.validators = new Map(); // schema id -> validate function (compiled once)
    this.decoder = new TextDecoder();
    this.summary = { messages: 0, invalid: 0, per_topic: {}, invalid_per_topic: {}, errors: [] };
  }

  validatorFor(schema) {
    if (!this.validators.has(schema.id)) {
      let validate = null;
      if (schema.encoding === "jsonschema") {
        try {
          validate = this.ajv.compile(JSON.parse(this.decoder.decode(schema.data)));
        } catch (err) {
          this.error(`schema ${schema.name} does not compile: ${err.message}`);
        }
      }
      this.validators.set(schema.id, validate);
    }
    return this.validators.get(schema.id);
  }

  error(text) {
    if (this.summary.errors.length < MAX_ERRORS_SHOWN) this.summary.errors.push(text);
  }

  check(message, channel, schema) {
    const topic = channel ? channel.topic : `<channel ${message.channelId}>`;
    const s = this.summary;
    s.messages += 1;
    s.per_topic[topic] = (s.per_topic[topic] ?? 0) + 1;
    let problem = null;
    if (!channel) {
      problem = "message on an unknown channel";
    } else if (channel.messageEncoding !== "json") {
      problem = `message encoding ${channel.messageEncoding}, not json`;
    } else {
      let payload;
      try {
        payload = JSON.parse(this.decoder.decode(message.data));
      } catch (err) {
        problem = `not JSON: ${err.message}`;
      }
      const validate = schema ? this.validatorFor(schema) : null;
      if (!problem && !validate) {
        problem = "no JSON schema for its channel";
      } else if (!problem && !validate(payload)) {
        problem = this.ajv.errorsText(validate.errors);
      }
    }
    if (problem) {
      s.invalid += 1;
      s.invalid_per_topic[topic] = (s.invalid_per_topic[topic] ?? 0) + 1;
      this.error(`${topic} @ ${message.logTime}: ${problem}`);
    }
  }
}

async function checkIndexed(handle, size, checker) {
  const reader = await McapIndexedReader.Initialize({
    readable: fileReadable(handle, size),
    decompressHandlers,
  });
  for await (const message of reader.readMessages({ validateCrcs: true })) {
    const channel = reader.channelsById.get(message.channelId);
    const schema = channel ? reader.schemasById.get(channel.schemaId) : undefined;
    checker.check(message, channel, schema);
  }
  let metadata = 0;
  for await (const _ of reader.readMetadata()) metadata += 1;
  let attachments = 0;
  for await (const _ of reader.readAttachments()) attachments += 1;
  return {
    profile: reader.header.profile,
    chunks: reader.chunkIndexes.length,
    metadata,
    attachments,
    statistics_message_count: reader.statistics ? Number(reader.statistics.messageCount) : null,
  };
}

async function checkStreaming(handle, size, checker) {
  const buffer = new Uint8Array(size);
  await handle.read(buffer, 0, size, 0);
  const reader = new McapStreamReader({ decompressHandlers });
  const schemas = new Map();
  const channels = new Map();
  let metadata = 0;
  let attachments = 0;
  let profile = "";
  let stopped = null;
  try {
    reader.append(buffer);
    for (let record; (record = reader.nextRecord()); ) {
      if (record.type === "Header") profile = record.profile;
      else if (record.type === "Schema") schemas.set(record.id, record);
      else if (record.type === "Channel") channels.set(record.id, record);
      else if (record.type === "Metadata") metadata += 1;
      else if (record.type === "Attachment") attachments += 1;
      else if (record.type === "Message") {
        const channel = channels.get(record.channelId);
        checker.check(record, channel, channel ? schemas.get(channel.schemaId) : undefined);
      }
    }
    if (!reader.done()) stopped = "the file ends before its footer";
  } catch (err) {
    stopped = err.message;
  }
  return { profile, metadata, attachments, stream_stopped: stopped };
}

async function main() {
  const path = process.argv[2];
  if (!path || process.argv.length > 3) {
    process.stderr.write("usage: node check.mjs FILE.mcap\n");
    process.exit(2);
  }
  let handle;
  try {
    handle = await open(path, "r");
  } catch (err) {
    process.stderr.write(`${path}: ${err.message}\n`);
    process.exit(2);
  }
  try {
    const { size } = await handle.stat();
    let checker = new Checker();
    let result = { file: path, indexed: true };
    try {
      Object.assign(result, await checkIndexed(handle, size, checker));
    } catch (err) {
      checker = new Checker(); // start over: the indexed pass may have counted part of the file
      result = { file: path, indexed: false, index_error: err.message };
      Object.assign(result, await checkStreaming(handle, size, checker));
    }
    Object.assign(result, checker.summary);
    process.stdout.write(JSON.stringify(result, null, 2) + "\n");
    process.exitCode = result.indexed && result.invalid === 0 ? 0 : 1;
  } finally {
    await handle.close();
  }
}

await main();
