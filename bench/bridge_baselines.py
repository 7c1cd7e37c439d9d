"""Baselines for bench_bridge.py's idle ping-pong: what the client and the machine alone give, measured in
the same run as the bridge, so that a figure taken on another day (the rosbridge_suite reference) can be
told apart from what the bridge itself adds.

  floor  a websockets server that answers each ping (a rosbridge ``publish`` on /bench/ping) with the pong
         frame at once: no ROS, no protocol. roslibpy's own round trip on this machine, now.
  least  the least a rospy bridge can do for the same ping: a thread reads the client's socket (websockets'
         sans-I/O protocol for the framing) and publishes the ping to ROS inline (std_msgs/String, no
         conversion layer); rospy's receive thread writes the pong frame itself (no hand-off). Every rospy-based bridge, rosbridge_suite
         included, does at least this work on the same path.

Both ignore every other op (subscribe, advertise, ...): they serve the bench's ping-pong and nothing else.
Usage: python bench/bridge_baselines.py floor|least [--cpus 1,2] [/bench/ping:=... /bench/pong:=...]
(prints "listening on ws://127.0.0.1:PORT"; the least bridge takes ROS remappings, the floor ignores them;
``--cpus`` pins the process to those CPUs, as unity_bridge's ``cpu_affinity`` pins the bridge)
"""
import asyncio
import json
import sys
import warnings

PING, PONG = "/bench/ping", "/bench/pong"


def _pong_frame(data):
    return json.dumps({"op": "publish", "topic": PONG, "msg": {"data": data}})


def _ping_data(frame):
    try:
        d = json.loads(frame)
    except ValueError:
        return None
    if isinstance(d, dict) and d.get("op") == "publish" and d.get("topic") == PING:
        return str(d.get("msg", {}).get("data", ""))
    return None


def floor():
    from websockets.asyncio.server import serve

    async def handler(ws):
        async for frame in ws:
            data = _ping_data(frame)
            if data is not None:
                await ws.send(_pong_frame(data))

    async def main():
        async with serve(handler, "127.0.0.1", 0, compression=None) as server:
            print(f"listening on ws://127.0.0.1:{next(iter(server.sockets)).getsockname()[1]}", flush=True)
            await asyncio.Future()
    asyncio.run(main())


def least():
    import socket
    import threading

    import rospy
    from std_msgs.msg import String
    from websockets.frames import Frame, Opcode
    from websockets.http11 import Request
    from websockets.server import ServerProtocol

    rospy.init_node("bench_least_bridge", anonymous=True, disable_signals=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SyntaxWarning)  # "explicit queue_size": synchronous on purpose
        pub = rospy.Publisher(PING, String, queue_size=None)
    clients = {}  # socket -> (ServerProtocol, lock)

    def flush(sock, proto):
        for data in proto.data_to_send():
            if data:
                sock.sendall(data)
            else:  # the close handshake is done: the server ends the TCP connection
                sock.shutdown(socket.SHUT_WR)

    def on_pong(m):  # rospy's receive thread writes the frame itself: no hand-off
        frame = _pong_frame(m.data).encode()
        for sock, (proto, lock) in list(clients.items()):
            with lock:
                try:
                    proto.send_text(frame)
                    flush(sock, proto)
                except Exception:
                    clients.pop(sock, None)
    rospy.Subscriber(PONG, String, on_pong, queue_size=100, tcp_nodelay=True)

    def serve_client(sock):  # one thread a client reads its socket and publishes the ping inline
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        proto, lock = ServerProtocol(), threading.Lock()
        try:
            while True:
                data = sock.recv(65536)
                if not data:
                    return
                with lock:
                    proto.receive_data(data)
                    events = proto.events_received()
                    for ev in events:
                        if isinstance(ev, Request):
                            proto.send_response(proto.accept(ev))
                            clients[sock] = (proto, lock)
                    flush(sock, proto)  # the handshake response, pongs to pings, close frames
                for ev in events:
                    if isinstance(ev, Frame) and ev.opcode is Opcode.TEXT:
                        data = _ping_data(ev.data.decode())
                        if data is not None:
                            pub.publish(String(data))
        except OSError:
            pass
        finally:
            clients.pop(sock, None)
            sock.close()

    srv = socket.create_server(("127.0.0.1", 0))
    print(f"listening on ws://127.0.0.1:{srv.getsockname()[1]}", flush=True)
    while True:
        conn, _ = srv.accept()
        threading.Thread(target=serve_client, args=(conn,), daemon=True).start()


if __name__ == "__main__":
    import argparse
    import os

    import rosgraph
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from unity_bridge.node import apply_cpu_affinity
    modes = {"floor": floor, "least": least}
    p = argparse.ArgumentParser(description="an idle baseline for bench_bridge.py")
    p.add_argument("mode", choices=sorted(modes))
    p.add_argument("--cpus", default="off", help="pin like the bridge's cpu_affinity (e.g. 1 or 2,3)")
    args = p.parse_args(rosgraph.myargv(sys.argv)[1:])  # ROS remappings (e.g. /bench/ping:=/x) go to rospy
    apply_cpu_affinity(args.cpus)  # before any thread starts, the same way the bridge pins itself
    modes[args.mode]()
