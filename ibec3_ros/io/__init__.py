"""Event messages and bags: CDR parsing, payload codecs, rosbags reading and writing."""

from .bag import (TopicInfo, TopicSummary, bag_topics, find_event_topic, iter_event_batches,
                  iter_raw_messages, open_bag, summarize_topic, write_event_bag)
from .cdr import DVS_EVENT_ARRAY, EVENT_PACKET, parse_dvs_event_array, parse_event_packet
from .codecs import ENCODINGS, make_decoder
from .decode import EVENT_MESSAGE_TYPES, EventStreamDecoder, StreamCounters

__all__ = [
    'DVS_EVENT_ARRAY', 'ENCODINGS', 'EVENT_MESSAGE_TYPES', 'EVENT_PACKET', 'EventStreamDecoder',
    'StreamCounters', 'TopicInfo', 'TopicSummary', 'bag_topics', 'find_event_topic',
    'iter_event_batches', 'iter_raw_messages', 'make_decoder', 'open_bag',
    'parse_dvs_event_array', 'parse_event_packet', 'summarize_topic', 'write_event_bag',
]
