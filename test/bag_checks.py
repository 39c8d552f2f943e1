"""Read a bag as outside tools do (mcap's seeking reader, rosbags) and check that it is whole."""

from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
import yaml


def mcap_counts(file):
    """
    Messages per topic of one .mcap file as mcap's seeking reader gives them (CRCs checked).

    The reader starts at the footer and the summary: it fails on a file without them. Asserts
    that the summary's statistics match the messages read.
    """
    with open(file, 'rb') as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, file
        counts = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    channels = summary.channels
    assert summary.statistics.message_count == sum(counts.values()), file
    assert {channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()
            if n} == counts, file
    return counts


def rosbags_counts(bag):
    """Messages per topic of a bag directory as ``rosbags.rosbag2.Reader`` reads them."""
    counts = {}
    with Reader(bag) as reader:
        for connection, _, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


def assert_whole(bag):
    """
    Assert that a bag directory is finished; return its messages per topic.

    metadata.yaml present (no temporary left) with counts that match the files, every file read
    by mcap's seeking reader, the folder by rosbags.
    """
    bag = Path(bag)
    assert not (bag / 'metadata.yaml.tmp').exists(), sorted(p.name for p in bag.iterdir())
    info = yaml.load((bag / 'metadata.yaml').read_text(),
                     Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
    info = info['rosbag2_bagfile_information']
    counts = {}
    for name in info['relative_file_paths']:
        for topic, count in mcap_counts(bag / name).items():
            counts[topic] = counts.get(topic, 0) + count
    listed = {entry['topic_metadata']['name']: entry['message_count']
              for entry in info['topics_with_message_count']}
    assert {topic: n for topic, n in listed.items() if n} == counts
    assert info['message_count'] == sum(counts.values())
    assert rosbags_counts(bag) == counts
    return counts
