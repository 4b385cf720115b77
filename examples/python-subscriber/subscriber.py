#!/usr/bin/env python3
"""Print every `xcav/plant/state` of a running xcav stack as one JSON line.

Written from shm-types/CONTRACT.md and the generated shm-types/python/xcav_contract.py only.
"""

import argparse
import json
import os
import pathlib
import sys
import time

import iceoryx2 as iox2

# The generated contract module lives in shm-types/python of this repository.
sys.path.insert(
    0, str(pathlib.Path(__file__).resolve().parents[2] / "shm-types" / "python")
)
import xcav_contract as xc  # noqa: E402

STATE = "xcav/plant/state"


def domain_node(domain: str) -> iox2.Node:
    """A node in the stack's domain: every iceoryx2 file carries the prefix `xcav_<domain>_`."""
    config = iox2.config.global_config()  # a copy; changing it changes nothing else
    config.global_cfg.prefix = iox2.FileName.new(f"xcav_{domain}_")
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new("python-subscriber"))
        .config(config)
        .create(iox2.ServiceType.Ipc)
    )


def pubsub_service(node: iox2.Node, name: str, payload):
    """Open (or, before the stack runs, create) a data service with the contract's settings."""
    type_name, max_publishers, history_size, max_buffer = xc.SERVICES[name]
    assert payload.type_name() == type_name, (payload.type_name(), type_name)
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .max_publishers(max_publishers)
        .history_size(history_size)
        .max_subscribers(xc.MAX_SUBSCRIBERS)
        .max_nodes(xc.MAX_NODES)
        .subscriber_max_buffer_size(max_buffer)
        .subscriber_max_borrowed_samples(xc.SUBSCRIBER_MAX_BORROWED_SAMPLES)
        .enable_safe_overflow(xc.ENABLE_SAFE_OVERFLOW)
        .open_or_create()
    )


def event_service(node: iox2.Node, name: str):
    """Open (or create) the event service `<name>/event` with the contract's settings."""
    return (
        node.service_builder(iox2.ServiceName.new(name + xc.EVENT_SUFFIX))
        .event()
        .max_notifiers(xc.EVENT_MAX_NOTIFIERS)
        .max_listeners(xc.EVENT_MAX_LISTENERS)
        .max_nodes(xc.EVENT_MAX_NODES)
        .open_or_create()
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default=os.environ.get("XCAV_DOMAIN"),
                        help="the stack's domain (default: $XCAV_DOMAIN)")
    parser.add_argument("--count", type=int, default=0,
                        help="stop after N states (default 0: until the stack ends)")
    parser.add_argument("--timeout", type=float, default=10.0,
                        help="give up after this many seconds without a state (default 10)")
    args = parser.parse_args()
    if not args.domain:
        parser.error("no domain: pass --domain NAME or set XCAV_DOMAIN")

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    try:
        node = domain_node(args.domain)
        service = pubsub_service(node, STATE, xc.PlantState)
        subscriber = service.subscriber_builder().create()
        event = event_service(node, STATE)
        listener = event.listener_builder().create()
        waitset = (
            iox2.WaitSetBuilder.new()
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )
        guard = waitset.attach_notification(listener)
    except Exception as error:  # iceoryx2 raises its own exception types
        print(f"subscriber: cannot join domain {args.domain!r}: {error!r}", file=sys.stderr)
        return 2

    printed = 0
    seen_publisher = False
    last_state = time.monotonic()
    # Wake at least every 200 ms to notice a stack that ended or the timeout.
    slice_ = iox2.Duration.from_millis(200)
    while True:
        (_, result) = waitset.wait_and_process_with_timeout(slice_)
        if result in (iox2.WaitSetRunResult.Interrupt,
                      iox2.WaitSetRunResult.TerminationRequest):
            print("subscriber: interrupted", file=sys.stderr)
            break
        listener.try_wait()  # consume the notifications that woke us
        while True:
            sample = subscriber.receive()
            if sample is None:
                break
            state = sample.payload().contents
            line = {
                "tick": state.header.tick,
                "time_s": state.time_s,
                "s": list(state.s),
                "dp_sys": state.dp_sys,
                "faults": state.faults,
            }
            sample.delete()  # hand the sample back at once (at most 2 may be borrowed)
            sys.stdout.write(json.dumps(line) + "\n")
            sys.stdout.flush()
            printed += 1
            last_state = time.monotonic()
            if args.count and printed >= args.count:
                return 0
        publishers = service.dynamic_config.number_of_publishers
        if publishers > 0:
            seen_publisher = True
        elif seen_publisher:
            print("subscriber: the plant left, the stack ended", file=sys.stderr)
            break
        if time.monotonic() - last_state > args.timeout:
            print(f"subscriber: no plant state for {args.timeout} s in domain "
                  f"{args.domain!r}", file=sys.stderr)
            break
    del guard
    if printed == 0:
        print("subscriber: received no plant state", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
