// RAII wrappers around the Fast DDS 2.9 entities the project uses.
//
// Every entity is created in order (participant -> topic -> publisher/writer, subscriber/reader),
// throws DdsError with context when creation fails, and is deleted in reverse order by its owner's
// destructor. Profiles come from an XML file (protocol/qos/*.xml); see docs/architecture.md.
#pragma once

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#include <chrono>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>

namespace insightmap::protocol {

struct DdsError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Absolute path of a QoS profile file shipped in protocol/qos ("localhost" -> .../localhost.xml).
// A name containing '/' is returned unchanged (a user's own file).
std::string qos_profile_path(const std::string& name);

// Loads the XML profiles of `xml_path` into the DomainParticipantFactory. Safe to call repeatedly
// for the same file. In Fast DDS 2.9.1 a profile that was not loaded this way is silently replaced
// by the stock transports, so every participant goes through here. Throws DdsError naming the file.
void load_profiles(const std::string& xml_path);

struct SecurityIdentity;  // security.hpp

// Changes a participant's QoS after its profile is applied and before it is created (tests use it
// to put a recording transport under a client).
using ParticipantQosHook = std::function<void(eprosima::fastdds::dds::DomainParticipantQos&)>;

// A DomainParticipant created from a named participant profile, with its own publisher and
// subscriber. Non-copyable, non-movable (listeners keep pointers to it).
class Participant {
 public:
  // xml_path: profile file; profile: participant profile name in it; domain: DDS domain id (0-232).
  // security: when given, the participant authenticates as that identity and every InsightMap
  // topic is access-controlled and encrypted (security.hpp); its files were checked by
  // load_security_identity. hook: see ParticipantQosHook.
  Participant(const std::string& xml_path, const std::string& profile, int domain,
              const SecurityIdentity* security = nullptr, const ParticipantQosHook& hook = {});
  ~Participant();
  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  eprosima::fastdds::dds::DomainParticipant* get() const { return participant_; }
  eprosima::fastdds::dds::Publisher* publisher() const { return publisher_; }
  eprosima::fastdds::dds::Subscriber* subscriber() const { return subscriber_; }
  const std::string& xml_path() const { return xml_path_; }
  int domain() const { return domain_; }

  // Registers `type` (once per type name) and creates or finds the topic `name`.
  eprosima::fastdds::dds::Topic* topic(const std::string& name, eprosima::fastdds::dds::TypeSupport type);

  // Writer/reader from the named data_writer/data_reader profile of this participant's XML file.
  // The returned entities belong to this participant and are deleted with it.
  eprosima::fastdds::dds::DataWriter* writer(eprosima::fastdds::dds::Topic* topic, const std::string& profile,
                                             eprosima::fastdds::dds::DataWriterListener* listener = nullptr);
  eprosima::fastdds::dds::DataReader* reader(eprosima::fastdds::dds::Topic* topic, const std::string& profile,
                                             eprosima::fastdds::dds::DataReaderListener* listener = nullptr);

 private:
  std::string xml_path_;
  int domain_;
  eprosima::fastdds::dds::DomainParticipant* participant_ = nullptr;
  eprosima::fastdds::dds::Publisher* publisher_ = nullptr;
  eprosima::fastdds::dds::Subscriber* subscriber_ = nullptr;
};

// Blocks until `writer` is matched with at least `count` readers or `timeout` passes.
// Returns whether the match happened.
bool wait_for_readers(eprosima::fastdds::dds::DataWriter* writer, int count, std::chrono::milliseconds timeout);

}  // namespace insightmap::protocol
