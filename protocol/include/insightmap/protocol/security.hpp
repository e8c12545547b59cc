// DDS Security for InsightMap participants (docs/security.md): the identity folders that
// scripts/dds-security-keys writes, the dds.sec.* properties that switch on Fast DDS 2.9's builtin
// plugins (PKI-DH authentication, Access-Permissions, AES-GCM-GMAC), and the per-identity topics
// the permissions confine each client to.
//
// Why per-identity topics and not partitions: the server must know WHO sent a request. With one
// reader per client identity on insightmap/request/<identity>, the reader a sample arrives on names
// its writer's authenticated identity, because access control (checked on both sides when
// endpoints match) lets only that identity publish there. A sample carries no partition, so with
// per-robot partitions on a shared topic the server could not tell senders apart without trusting
// discovery data. Fast DDS 2.9 enforces both topic and partition rules; topic rules are the simpler
// of the two (DDS partition names are themselves patterns).
#pragma once

#include <fastrtps/rtps/attributes/PropertyPolicy.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace insightmap::protocol {

// A missing, unreadable or invalid security file; what() starts with "security: <path>: ".
struct SecurityError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// One identity folder (OUT/<name>/ of scripts/dds-security-keys). Paths are absolute.
struct SecurityIdentity {
  std::string dir;
  std::string name;  // identity.json "name": the suffix of its topics ("robotA")
  std::string role;  // identity.json "role": server | robot | admin
  std::string identity_ca, certificate, private_key;       // identity_ca.cert.pem, cert.pem, key.pem
  std::string permissions_ca, governance, permissions;     // permissions_ca.cert.pem, governance.p7s, permissions.p7s
  std::string crl;  // identity_crl.pem when the folder has one (after --revoke), else ""
};

// Reads DIR/identity.json and checks every file before Fast DDS sees it (Fast DDS only logs why a
// secure participant could not be created): both CA certificates parse and are valid now; cert.pem
// is valid now, verifies against identity_ca and belongs to key.pem; governance.p7s and
// permissions.p7s are S/MIME documents signed by permissions_ca; identity_crl.pem, when present, is
// a CRL signed by identity_ca that does not list cert.pem. Throws SecurityError naming the first bad
// file and why.
SecurityIdentity load_security_identity(const std::string& dir);

// Adds the dds.sec.* properties of `id` (file:// URIs of its files; builtin.PKI-DH,
// builtin.Access-Permissions, builtin.AES-GCM-GMAC; the CRL when there is one, so that peers with a
// revoked certificate fail authentication) to a participant's property policy.
void add_security_properties(const SecurityIdentity& id, eprosima::fastrtps::rtps::PropertyPolicy& properties);

// The client identities the server serves: the server folder's access.json
// ({"robots": [...], "admins": [...]}). Throws SecurityError naming the file.
struct AccessList {
  std::vector<std::string> robots, admins;
};
AccessList load_access_list(const std::string& dir);

// Identity names are topic suffixes and permission patterns: [A-Za-z][A-Za-z0-9_-]{0,62}.
bool valid_identity_name(const std::string& name);

// Topics of a client identity: insightmap/request/<identity> etc.; "" = the open domain's shared
// insightmap/request, insightmap/frames, insightmap/reply.
std::string request_topic(const std::string& identity);
std::string frames_topic(const std::string& identity);
std::string reply_topic(const std::string& identity);

}  // namespace insightmap::protocol
