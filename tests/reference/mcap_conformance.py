"""The MCAP project's conformance cases, written as MCAP files by the project's own Python writer.

The conformance folder's `.mcap` files are stored in Git LFS and do not come with the repository;
their JSON twins, which list every record, do. Each case is written from its JSON with the
features its name states: ch (chunked; zstd and lz4 by turns), mx (message indexes),
chx (chunk indexes), ax (attachment indexes), mdx (metadata indexes), rch and rsh (channels and
schemas repeated in the summary), st (statistics), sum (summary offsets). Padding (pad) is a
reader's tolerance the writer cannot produce and is left out.

    python mcap_conformance.py CONFORMANCE_DIR OUT_DIR
"""

import json
import sys
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer


def fields(record):
    return dict((name, value) for name, value in record["fields"])


def write_case(json_path, out_path, turn):
    features = set(json_path.stem.split("-")[1:])
    index = IndexType.NONE
    for flag, kind in [("mx", IndexType.MESSAGE), ("chx", IndexType.CHUNK), ("ax", IndexType.ATTACHMENT), ("mdx", IndexType.METADATA)]:
        if flag in features:
            index |= kind
    records = json.loads(json_path.read_text())["records"]
    with open(out_path, "wb") as stream:
        writer = Writer(
            stream,
            compression=[CompressionType.ZSTD, CompressionType.LZ4][turn % 2],
            index_types=index,
            repeat_channels="rch" in features,
            repeat_schemas="rsh" in features,
            use_chunking="ch" in features,
            use_statistics="st" in features,
            use_summary_offsets="sum" in features,
        )
        header = fields(records[0])
        writer.start(profile=header["profile"], library=header["library"])
        schema_ids = {}
        channel_ids = {}
        for record in records[1:]:
            f = fields(record)
            kind = record["type"]
            if kind == "Schema":
                schema_ids[f["id"]] = writer.register_schema(
                    name=f["name"], encoding=f["encoding"], data=bytes(int(b) for b in f["data"])
                )
            elif kind == "Channel":
                channel_ids[f["id"]] = writer.register_channel(
                    topic=f["topic"],
                    message_encoding=f["message_encoding"],
                    schema_id=schema_ids.get(f["schema_id"], 0),
                    metadata=f["metadata"],
                )
            elif kind == "Message":
                writer.add_message(
                    channel_id=channel_ids[f["channel_id"]],
                    log_time=int(f["log_time"]),
                    data=bytes(int(b) for b in f["data"]),
                    publish_time=int(f["publish_time"]),
                    sequence=int(f["sequence"]),
                )
            elif kind == "Attachment":
                writer.add_attachment(
                    create_time=int(f["create_time"]),
                    log_time=int(f["log_time"]),
                    name=f["name"],
                    media_type=f["media_type"],
                    data=bytes(int(b) for b in f["data"]),
                )
            elif kind == "Metadata":
                writer.add_metadata(name=f["name"], data=f["metadata"])
        writer.finish()


def main(conformance, out):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = sorted(Path(conformance).glob("*/*.json"))
    for turn, case in enumerate(cases):
        if "pad" in case.stem.split("-")[1:]:
            continue
        write_case(case, out / (case.stem + ".mcap"), turn)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
