"""The interface packages built from msg/ import and carry traffic between processes."""

import json

from conftest import helper


def test_event_messages_cross_processes(processes):
    count = 5
    receiver = processes(helper('receive_events.py', count))
    receiver.wait_for('^ready', 30)
    publisher = processes(helper('publish_events.py', count))
    publisher.wait_for('^published', 40)
    receiver.wait_for('^done', 30)
    records = [json.loads(line) for line in receiver.output.splitlines() if line.startswith('{')]
    dvs = sorted((r for r in records if r['type'] == 'dvs'), key=lambda r: r['stamp'])
    packets = sorted((r for r in records if r['type'] == 'packet'), key=lambda r: r['seq'])
    assert len(dvs) == count and len(packets) == count
    for k, r in enumerate(dvs):
        assert r['stamp'] == 100 + k and r['width'] == 346
        assert r['x'] == [10 * k + i for i in range(k + 1)]
        assert r['y'] == [5 + i for i in range(k + 1)]
        assert r['ns'] == [1000 * i for i in range(k + 1)]
        assert r['pol'] == [bool(i % 2) for i in range(k + 1)]
    for k, r in enumerate(packets):
        assert r['seq'] == 100 + k and r['time_base'] == 123456789 + k
        assert r['encoding'] == 'libcaer_cmp' and r['payload'] == list(range(k + 4))


def test_built_event_packet_matches_the_real_type_hash(shared_data):
    """Our EventPacket is the released type: same RIHS01 hash as a real recording's."""
    import yaml
    from ament_index_python.packages import get_package_share_directory
    meta = yaml.safe_load((shared_data / 'real_prophesee_evt3' / 'metadata.yaml').read_text())
    topic = meta['rosbag2_bagfile_information']['topics_with_message_count'][0]['topic_metadata']
    share = get_package_share_directory('event_camera_msgs')
    description = json.loads(open(f'{share}/msg/EventPacket.json').read())
    ours = description['type_hashes'][0]['hash_string']
    assert topic['type_description_hash'] == ours
