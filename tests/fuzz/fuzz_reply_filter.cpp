// Fuzz target: protocol::reply_client_id, the content filter every client's reply reader (and the
// server's reply writer, per matched reader) runs on each serialized wire::Reply.
//
// Properties besides "no crash, no over-read": when the full deserialiser also reads the sample
// and its client_id string is NUL-terminated as CDR writes it, the filter reads the same id (so a
// client is never handed another client's reply, nor denied its own).
#include "fuzz_util.hpp"

#include "insightmap/protocol/reply_filter.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <fastcdr/exceptions/Exception.h>

#include <cstring>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using eprosima::fastrtps::rtps::SerializedPayload_t;
  SerializedPayload_t payload(static_cast<uint32_t>(size));
  if (size) std::memcpy(payload.data, data, size);
  payload.length = static_cast<uint32_t>(size);
  const auto id = insightmap::protocol::reply_client_id(payload);

  insightmap::wire::ReplyPubSubType type;
  insightmap::wire::Reply reply;
  bool whole = false;
  try {
    whole = type.deserialize(&payload, &reply);
  } catch (const eprosima::fastcdr::exception::Exception&) {
  }
  // The string's length field at byte 8; its last byte (the NUL) at 12 + len - 1.
  if (whole && id && size >= 12 + id->size() + 1 && data[12 + id->size()] == 0 && *id != reply.client_id())
    insightmap::fuzz::property_failed("reply_client_id read '" + *id + "', the deserialiser '" + reply.client_id() + "'");
  return 0;
}
