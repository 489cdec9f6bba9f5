"""fsactors.dataplane: brokerless pub/sub between the hosts of a run (Unix sockets, TCP, ZeroMQ)."""
