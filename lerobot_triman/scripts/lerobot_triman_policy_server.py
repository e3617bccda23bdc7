"""lerobot-triman-policy-server: LeRobot's async-inference policy server, serving this plugin's policies too.

LeRobot's server (`python -m lerobot.async_inference.policy_server`) refuses any policy type outside its list
`SUPPORTED_POLICIES` and never imports plugins. This entry point imports the plugin (registering `act_siglip2`
with LeRobot's policy factory), adds the plugin's chunking policy types to that list, and runs LeRobot's own
`serve()` unchanged: same flags (`--host --port --fps --inference_latency --obs_queue_timeout`), same gRPC
protocol, so LeRobot's stock robot client (`python -m lerobot.async_inference.robot_client`, which imports
plugins itself) drives `triman_piper` against it.
"""

PLUGIN_POLICIES = ("act_siglip2",)  # action-chunking policies: the async protocol streams their chunks


def main() -> None:
    from lerobot.async_inference import constants, policy_server
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    # `policy_server` imported the list object itself: extend it in place so both names see the plugin's types.
    constants.SUPPORTED_POLICIES.extend(t for t in PLUGIN_POLICIES if t not in constants.SUPPORTED_POLICIES)
    assert policy_server.SUPPORTED_POLICIES is constants.SUPPORTED_POLICIES
    policy_server.serve()


if __name__ == "__main__":
    main()
