"""Set parameters of a node through its ~/set_parameters service; print the results.

Usage: set_parameters.py NODE NAME:=VALUE [...]  (values parsed as YAML)
"""

import json
import sys

import rclpy
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
import yaml


def main() -> None:
    node_name = sys.argv[1]
    params = []
    for arg in sys.argv[2:]:
        name, text = arg.split(':=', 1)
        params.append(Parameter(name, value=yaml.safe_load(text)).to_parameter_msg())
    rclpy.init()
    node = rclpy.create_node('test_parameter_client')
    set_client = node.create_client(SetParameters, f'{node_name}/set_parameters')
    get_client = node.create_client(GetParameters, f'{node_name}/get_parameters')
    set_client.wait_for_service(timeout_sec=20)
    results = []
    for p in params:  # one at a time, so each gets its own verdict
        future = set_client.call_async(SetParameters.Request(parameters=[p]))
        rclpy.spin_until_future_complete(node, future, timeout_sec=20)
        r = future.result().results[0]
        results.append({'name': p.name, 'successful': r.successful, 'reason': r.reason})
    future = get_client.call_async(GetParameters.Request(names=[p.name for p in params]))
    rclpy.spin_until_future_complete(node, future, timeout_sec=20)
    values = [parameter_value_to_python(v) for v in future.result().values]
    print('PARAMS ' + json.dumps({'results': results, 'values': values}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
