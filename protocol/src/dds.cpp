#include "insightmap/protocol/dds.hpp"

#include "insightmap/protocol/security.hpp"

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>

#include <filesystem>
#include <mutex>
#include <set>
#include <thread>

namespace insightmap::protocol {

namespace dds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;

std::string qos_profile_path(const std::string& name) {
  if (name.find('/') != std::string::npos) return name;
  return std::string(INSIGHTMAP_QOS_DIR) + "/" + name + ".xml";
}

void load_profiles(const std::string& xml_path) {
  static std::mutex mutex;
  static std::set<std::string> loaded;
  std::lock_guard<std::mutex> lock(mutex);
  if (loaded.count(xml_path)) return;
  if (!std::filesystem::exists(xml_path)) throw DdsError("QoS profile file '" + xml_path + "' does not exist");
  auto* factory = dds::DomainParticipantFactory::get_instance();
  // Without load_profiles() Fast DDS 2.9.1 never reads its default XML sources, and without
  // load_XML_profiles_file() our named profiles do not exist: creation would silently fall back
  // to the stock transports (multicast discovery, 64 KB UDP buffers).
  factory->load_profiles();
  if (factory->load_XML_profiles_file(xml_path) != ReturnCode_t::RETCODE_OK)
    throw DdsError("cannot parse QoS profile file '" + xml_path + "'");
  loaded.insert(xml_path);
}

Participant::Participant(const std::string& xml_path, const std::string& profile, int domain,
                         const SecurityIdentity* security, const ParticipantQosHook& hook)
    : xml_path_(xml_path), domain_(domain) {
  if (domain < 0 || domain > 232) throw DdsError("DDS domain " + std::to_string(domain) + " is out of range [0, 232]");
  load_profiles(xml_path);
  auto* factory = dds::DomainParticipantFactory::get_instance();
  if (!security && !hook) {
    participant_ = factory->create_participant_with_profile(static_cast<dds::DomainId_t>(domain), profile);
  } else {
    dds::DomainParticipantQos qos;
    if (factory->get_participant_qos_from_profile(profile, qos) != ReturnCode_t::RETCODE_OK)
      throw DdsError("no participant profile '" + profile + "' in '" + xml_path + "'");
    if (security) add_security_properties(*security, qos.properties());
    if (hook) hook(qos);
    participant_ = factory->create_participant(static_cast<dds::DomainId_t>(domain), qos);
  }
  if (!participant_ && security)
    throw DdsError("cannot create the secure DDS participant of identity '" + security->name + "' (" + security->dir +
                   ") on domain " + std::to_string(domain) + ": Fast DDS's security plugins refused it (its log says why)");
  if (!participant_)
    throw DdsError("cannot create DDS participant from profile '" + profile + "' in '" + xml_path + "' on domain " +
                   std::to_string(domain));
  publisher_ = participant_->create_publisher(dds::PUBLISHER_QOS_DEFAULT);
  subscriber_ = participant_->create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
  if (!publisher_ || !subscriber_) {
    participant_->delete_contained_entities();
    factory->delete_participant(participant_);
    throw DdsError("cannot create DDS publisher/subscriber on domain " + std::to_string(domain));
  }
}

Participant::~Participant() {
  if (!participant_) return;
  participant_->delete_contained_entities();
  dds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
}

dds::Topic* Participant::topic(const std::string& name, dds::TypeSupport type) {
  if (!participant_->find_type(type.get_type_name())) {
    if (type.register_type(participant_) != ReturnCode_t::RETCODE_OK)
      throw DdsError("cannot register DDS type '" + type.get_type_name() + "'");
  }
  if (auto* desc = participant_->lookup_topicdescription(name)) return static_cast<dds::Topic*>(desc);
  auto* t = participant_->create_topic(name, type.get_type_name(), dds::TOPIC_QOS_DEFAULT);
  if (!t) throw DdsError("cannot create DDS topic '" + name + "'");
  return t;
}

dds::DataWriter* Participant::writer(dds::Topic* topic, const std::string& profile, dds::DataWriterListener* listener) {
  auto* w = publisher_->create_datawriter_with_profile(topic, profile, listener);
  if (!w) throw DdsError("cannot create DDS writer on '" + topic->get_name() + "' from profile '" + profile + "'");
  return w;
}

dds::DataReader* Participant::reader(dds::Topic* topic, const std::string& profile, dds::DataReaderListener* listener) {
  auto* r = subscriber_->create_datareader_with_profile(topic, profile, listener);
  if (!r) throw DdsError("cannot create DDS reader on '" + topic->get_name() + "' from profile '" + profile + "'");
  return r;
}

bool wait_for_readers(dds::DataWriter* writer, int count, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    dds::PublicationMatchedStatus status;
    writer->get_publication_matched_status(status);
    if (status.current_count >= count) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return false;
}

}  // namespace insightmap::protocol
