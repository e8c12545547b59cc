// The DDS echo anchor of insightmap-bench's transport phase (docs/benchmark.md): what the
// middleware alone costs for one navigation step's request and reply.
//
// The echo runs in its own process, as insightmapd does, with the server's QoS profiles, topics
// (insightmap/frames in, insightmap/reply out), wire types and the reply content filter, but no
// server logic: each Request is answered at once with a Reply of a fixed serialized size. The
// requester is a bare participant with the client's profiles: write, then wait on the reply
// reader.
#pragma once

#include "insightmap/wire/insightmap.h"

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace insightmap::bench {

// Serves until SIGTERM/SIGINT or `max_seconds`. Every reply is padded (error_message) to
// `reply_bytes` serialized bytes (at least the smallest Reply). Returns the process exit code.
int run_echo_server(const std::string& qos, int domain, std::size_t reply_bytes, double max_seconds);

// Serialized CDR size of a wire message, as DDS sends it (encapsulation included).
std::size_t serialized_bytes(const wire::Request& r);
std::size_t serialized_bytes(const wire::Reply& r);

class EchoRequester {
 public:
  // Creates the participant; connect() then waits for the echo server.
  EchoRequester(const std::string& qos, int domain);
  ~EchoRequester();
  EchoRequester(const EchoRequester&) = delete;
  EchoRequester& operator=(const EchoRequester&) = delete;
  // Waits until the echo's reader and writer matched and one round trip came back; throws
  // std::runtime_error naming the domain after `timeout_ms`.
  void connect(int timeout_ms);
  // One request (id.client_id and id.seq are set here) -> its reply; round trip in ms. Throws
  // std::runtime_error when no reply comes within `timeout_ms`.
  double round_trip_ms(wire::Request request, int timeout_ms);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace insightmap::bench
