"""Shared-memory buffer pools, frame channels with credits, and links.

This is the data plane the node runtime (DRM/DSM/FSM) is built on. One :class:`Endpoint` per
node holds its outputs and its connections (:class:`Link`); every connection is opened by the
*consumer* towards its producer's listener and authenticated with the cluster secret.

Producer node (e.g. PC 1, output ``out``)::

    from rpv_async.channel import Endpoint, FrameMeta, LinkHandler

    ep = Endpoint(cluster="demo", pc=1, secret=secret, handler=my_handler)
    out = ep.add_output("out", shape=(240, 320, 2), dtype="uint8", buffers=3)
    path = await ep.listen_unix(f"{run_dir}/1.sock")        # same-host consumers
    host, port = await ep.listen_tcp("127.0.0.1", 0)         # remote consumers; 0 = any port
    await out.wait_subscribers(2)                            # both consumers connected
    await ep.wait_links(3, kind="control", role="server")    # ... and 3 control links

    slot = await out.acquire()          # or out.try_acquire() -> WriteSlot | None
    slot.array[...] = image             # slot.array IS the shared-memory send buffer
    out.publish(slot, FrameMeta(frame=t, capture_ts=ts))     # non-blocking, to every consumer
    # round robin (temporal parallelism): out.publish(slot, meta, to=[some_link])

Consumer node (PC 2, input ``in`` fed by ``1.out``)::

    ep = Endpoint(cluster="demo", pc=2, secret=secret, handler=my_handler)
    link = await ep.connect_unix(path, output="out", input="in",
                                 shape=(240, 320, 2), dtype="uint8")
    # or: await ep.connect_tcp(host, port, output=..., ...)  (payload lands in our own pool)
    frame = await link.input.receive()  # or try_receive() / try_receive_latest()
    frame.array                         # read-only view (the producer's buffer on one host)
    frame.meta.frame, frame.meta.capture_ts, frame.meta.hops, frame.meta.flags
    frame.release()                     # CREDIT: the producer may reuse that buffer
    link.input.set_callback(fn)         # or: fn(frame) at once on arrival, no queue/wake-up

Control traffic (FSS, CONTROL and ASYNC values) rides the same links in both directions::

    link = await cam_ep.connect_unix(sync_path)        # control-only link to the sync node
    sync_link.send_fss(t, due)                         # on the sync node's server-side link
    link.send_control("done", {"frames": 300})
    class MyHandler(LinkHandler):
        def on_link(self, link): ...                   # a link finished its handshake
        def on_fss(self, link, t, due): ...
        def on_control(self, link, kind, data): ...
        def on_async(self, link, name, value, ts): ...  # link.send_async(name, value, ts)
        def on_closed(self, link, exc): ...            # exc: None = clean close

Buffers: a producer's ``buffers`` bound the frames in flight on an edge (a slot is reused
only after every consumer released it). A consumer's receive pool (TCP) has as many slots as
the producer (the producer's buffer index names the slot), so a consumer that keeps
``i_num`` frames needs the producer to have at least ``i_num + 1`` buffers to make progress.
``Endpoint(authorize=...)`` lets the node refuse authenticated peers its plan does not expect.

On the producer, ``ep.links`` / ``ep.links_to(pc)`` list the server-side links (their
``peer_pc``, ``kind``, ``output_name``, ``input_name`` say who asked for what).
``statistics()`` exists on endpoints, links, outputs and inputs. In tests, use
:class:`rpv_async.testing.memory.MemoryNetwork` instead of sockets (same code paths, fds
passed in-process; ``fd_passing=False`` gives the TCP-style copying path).
"""

from __future__ import annotations

from rpv_async.channel._endpoint import Endpoint
from rpv_async.channel._input import InputChannel
from rpv_async.channel._link import Link, LinkHandler
from rpv_async.channel._meta import FLAG_INCOMPLETE, FrameMeta, ReceivedFrame
from rpv_async.channel._output import OutputChannel, WriteSlot
from rpv_async.channel._pool import BufferPool

__all__ = [
    "FLAG_INCOMPLETE",
    "BufferPool",
    "Endpoint",
    "FrameMeta",
    "InputChannel",
    "Link",
    "LinkHandler",
    "OutputChannel",
    "ReceivedFrame",
    "WriteSlot",
]
