"""Every MCAP file the project writes is read back with ``mcap``'s own reader:
records and chunk CRCs, the summary, and every message decoded with its schema."""
import collections
import json

from mcap.decoder import DecoderFactory as _Base
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory


class JsonDecoderFactory(_Base):
    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json" and schema is not None and schema.encoding == "jsonschema":
            return json.loads
        return None


def validate_mcap(path, complete=True) -> collections.Counter:
    """Topic -> message count; raises on any record, CRC or decoding error.
    ``complete=False`` accepts a file whose writer was killed: its records are
    read (CRCs checked) up to the tail the writer did not finish."""
    counts = collections.Counter()
    with open(path, "rb") as fh:
        try:
            for _ in StreamReader(fh, validate_crcs=True).records:
                pass
        except EndOfFile:
            if complete:
                raise
    if not complete:
        return counts
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for _, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] += 1
        assert sum(counts.values()) == summary.statistics.message_count
    return counts
