// Reading insightmapd's metrics endpoint (GET on 127.0.0.1 only; docs/server.md "Metrics"), for
// the benchmark's CPU accounting and the tests.
#pragma once

#include <chrono>
#include <map>
#include <string>

namespace insightmap::clients {

// A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, read back, closed).
// Throws std::runtime_error when no socket can be bound.
int free_local_port();

// The whole HTTP/1.1 response (status line, headers, body) to GET `path` from 127.0.0.1:`port`,
// or "" when the connection fails or nothing arrives within `timeout` (per receive).
std::string http_get_local(int port, const std::string& path,
                           std::chrono::milliseconds timeout = std::chrono::milliseconds(2000));

// Samples of a Prometheus text exposition (0.0.4): "name{labels}" (as written) -> value. Comment
// lines and lines that do not end in a number are skipped; an HTTP response's headers are skipped.
std::map<std::string, double> parse_prometheus(const std::string& text);

}  // namespace insightmap::clients
