"""The Fast DDS profile every mtd node loads: Fast DDS reads it whole, and its settings are what it says."""

import subprocess
import sys
import xml.dom.minidom

from mtd_bringup.processes import isolated_env
from mtd_interfaces.node_main import FASTDDS_PROFILE

NODE = '''
import rclpy
rclpy.init()
rclpy.create_node('profile_check').destroy_node()
rclpy.shutdown()
print('made a node', flush=True)
'''


def test_the_profile_is_well_formed_and_fast_dds_loads_it_without_an_error(domain):
    """A stray '--' in its comment once made it malformed XML, which Fast DDS would reject as a whole."""
    xml.dom.minidom.parse(str(FASTDDS_PROFILE))
    env = dict(isolated_env(domain), FASTRTPS_DEFAULT_PROFILES_FILE=str(FASTDDS_PROFILE),
               FASTDDS_DEFAULT_PROFILES_FILE=str(FASTDDS_PROFILE))
    proc = subprocess.run([sys.executable, '-c', NODE], env=env, capture_output=True, text=True, timeout=60)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0 and 'made a node' in proc.stdout, output
    assert 'Error' not in output and 'XMLPARSER' not in output, output


def test_the_profile_sets_what_its_comment_says():
    doc = xml.dom.minidom.parse(str(FASTDDS_PROFILE))

    def text(tag):
        (node,) = doc.getElementsByTagName(tag)
        return ''.join(n.data for n in node.getElementsByTagName('sec')[0].childNodes), \
            ''.join(n.data for n in node.getElementsByTagName('nanosec')[0].childNodes)
    assert text('leaseAnnouncement') == ('1', '0')
    assert text('heartbeatPeriod') == ('0', '100000000')
