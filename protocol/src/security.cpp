#include "insightmap/protocol/security.hpp"

#include "insightmap/protocol/wire.hpp"

#include <nlohmann/json.hpp>
#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/pkcs7.h>
#include <openssl/x509.h>
#include <openssl/x509_vfy.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <regex>
#include <sstream>

namespace insightmap::protocol {

namespace fs = std::filesystem;

namespace {

// RAII for the OpenSSL objects used here.
struct BioFree { void operator()(BIO* b) const { BIO_free(b); } };
struct X509Free { void operator()(X509* x) const { X509_free(x); } };
struct KeyFree { void operator()(EVP_PKEY* k) const { EVP_PKEY_free(k); } };
struct StoreFree { void operator()(X509_STORE* s) const { X509_STORE_free(s); } };
struct CtxFree { void operator()(X509_STORE_CTX* c) const { X509_STORE_CTX_free(c); } };
struct Pkcs7Free { void operator()(PKCS7* p) const { PKCS7_free(p); } };
struct CrlFree { void operator()(X509_CRL* c) const { X509_CRL_free(c); } };
using Bio = std::unique_ptr<BIO, BioFree>;
using Cert = std::unique_ptr<X509, X509Free>;

[[noreturn]] void fail(const std::string& path, const std::string& why) {
  throw SecurityError("security: " + path + ": " + why);
}

std::string openssl_error() {
  const unsigned long e = ERR_get_error();
  ERR_clear_error();
  if (e == 0) return "unknown OpenSSL error";
  char buf[256];
  ERR_error_string_n(e, buf, sizeof buf);
  return buf;
}

std::string read_file(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) fail(path, "missing");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot be read");
  std::ostringstream s;
  s << in.rdbuf();
  if (s.str().empty()) fail(path, "is empty");
  return s.str();
}

Bio memory_bio(const std::string& bytes) { return Bio(BIO_new_mem_buf(bytes.data(), static_cast<int>(bytes.size()))); }

// A PEM certificate that is valid now.
Cert load_certificate(const std::string& path) {
  const std::string pem = read_file(path);
  Bio bio = memory_bio(pem);
  Cert cert(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr));
  if (!cert) fail(path, "is not a PEM certificate (" + openssl_error() + ")");
  if (X509_cmp_current_time(X509_get0_notBefore(cert.get())) > 0) fail(path, "certificate is not valid yet");
  if (X509_cmp_current_time(X509_get0_notAfter(cert.get())) < 0) fail(path, "certificate has expired");
  return cert;
}

std::unique_ptr<X509_STORE, StoreFree> store_of(X509* ca) {
  std::unique_ptr<X509_STORE, StoreFree> store(X509_STORE_new());
  X509_STORE_add_cert(store.get(), ca);
  return store;
}

void verify_certificate(X509* cert, X509* ca, const std::string& path, const std::string& ca_path) {
  auto store = store_of(ca);
  std::unique_ptr<X509_STORE_CTX, CtxFree> ctx(X509_STORE_CTX_new());
  X509_STORE_CTX_init(ctx.get(), store.get(), cert, nullptr);
  if (X509_verify_cert(ctx.get()) != 1)
    fail(path, std::string("does not verify against ") + ca_path + " (" +
                   X509_verify_cert_error_string(X509_STORE_CTX_get_error(ctx.get())) + ")");
}

// An S/MIME document signed (text mode, as Fast DDS's Access-Permissions reads it) by `ca`.
void verify_signed_document(const std::string& path, X509* ca, const std::string& ca_path) {
  const std::string smime = read_file(path);
  Bio bio = memory_bio(smime);
  BIO* content = nullptr;
  std::unique_ptr<PKCS7, Pkcs7Free> p7(SMIME_read_PKCS7(bio.get(), &content));
  Bio content_owner(content);
  if (!p7) fail(path, "is not an S/MIME document (" + openssl_error() + ")");
  auto store = store_of(ca);
  Bio out(BIO_new(BIO_s_mem()));
  if (PKCS7_verify(p7.get(), nullptr, store.get(), content, out.get(), PKCS7_TEXT) != 1)
    fail(path, "signature does not verify against " + ca_path + " (" + openssl_error() + ")");
}

}  // namespace

bool valid_identity_name(const std::string& name) {
  static const std::regex re("[A-Za-z][A-Za-z0-9_-]{0,62}");
  return std::regex_match(name, re);
}

SecurityIdentity load_security_identity(const std::string& dir_in) {
  std::error_code ec;
  if (dir_in.empty() || !fs::is_directory(dir_in, ec))
    throw SecurityError("security: " + dir_in + ": not a directory (an identity folder of scripts/dds-security-keys)");
  SecurityIdentity id;
  id.dir = fs::absolute(dir_in).lexically_normal().string();
  const auto file = [&](const char* name) { return (fs::path(id.dir) / name).string(); };
  const std::string meta_path = file("identity.json");
  try {
    const auto meta = nlohmann::json::parse(read_file(meta_path));
    id.name = meta.at("name").get<std::string>();
    id.role = meta.at("role").get<std::string>();
  } catch (const nlohmann::json::exception& e) {
    fail(meta_path, std::string("is not {\"name\", \"role\", ...} JSON (") + e.what() + ")");
  }
  if (!valid_identity_name(id.name)) fail(meta_path, "name '" + id.name + "' is not [A-Za-z][A-Za-z0-9_-]{0,62}");
  if (id.role != "server" && id.role != "robot" && id.role != "admin")
    fail(meta_path, "role '" + id.role + "' is not one of server, robot, admin");
  id.identity_ca = file("identity_ca.cert.pem");
  id.certificate = file("cert.pem");
  id.private_key = file("key.pem");
  id.permissions_ca = file("permissions_ca.cert.pem");
  id.governance = file("governance.p7s");
  id.permissions = file("permissions.p7s");

  const Cert identity_ca = load_certificate(id.identity_ca);
  const Cert permissions_ca = load_certificate(id.permissions_ca);
  const Cert cert = load_certificate(id.certificate);
  verify_certificate(cert.get(), identity_ca.get(), id.certificate, id.identity_ca);
  {
    const std::string pem = read_file(id.private_key);
    Bio bio = memory_bio(pem);
    std::unique_ptr<EVP_PKEY, KeyFree> key(PEM_read_bio_PrivateKey(bio.get(), nullptr, nullptr, nullptr));
    if (!key) fail(id.private_key, "is not a PEM private key (" + openssl_error() + ")");
    if (X509_check_private_key(cert.get(), key.get()) != 1) fail(id.private_key, "does not belong to " + id.certificate);
  }
  verify_signed_document(id.governance, permissions_ca.get(), id.permissions_ca);
  verify_signed_document(id.permissions, permissions_ca.get(), id.permissions_ca);
  const std::string crl_path = file("identity_crl.pem");
  if (fs::exists(crl_path, ec)) {
    const std::string pem = read_file(crl_path);
    Bio bio = memory_bio(pem);
    std::unique_ptr<X509_CRL, CrlFree> crl(PEM_read_bio_X509_CRL(bio.get(), nullptr, nullptr, nullptr));
    if (!crl) fail(crl_path, "is not a PEM CRL (" + openssl_error() + ")");
    if (X509_CRL_verify(crl.get(), X509_get0_pubkey(identity_ca.get())) != 1)
      fail(crl_path, "is not signed by " + id.identity_ca);
    // With a CRL, Fast DDS refuses every peer once it is past its next update.
    if (X509_CRL_get0_nextUpdate(crl.get()) && X509_cmp_current_time(X509_CRL_get0_nextUpdate(crl.get())) < 0)
      fail(crl_path, "has expired (run scripts/dds-security-keys again to renew it)");
    X509_REVOKED* revoked = nullptr;
    if (X509_CRL_get0_by_cert(crl.get(), &revoked, cert.get()) == 1)
      fail(id.certificate, "is revoked (" + crl_path + ")");
    id.crl = crl_path;
  }
  return id;
}

void add_security_properties(const SecurityIdentity& id, eprosima::fastrtps::rtps::PropertyPolicy& policy) {
  auto& p = policy.properties();
  const auto uri = [](const std::string& path) { return "file://" + path; };
  p.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_ca", uri(id.identity_ca));
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_certificate", uri(id.certificate));
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.private_key", uri(id.private_key));
  if (!id.crl.empty()) p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_crl", uri(id.crl));
  p.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions_ca", uri(id.permissions_ca));
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.governance", uri(id.governance));
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions", uri(id.permissions));
  p.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
}

AccessList load_access_list(const std::string& dir) {
  const std::string path = (fs::path(dir) / "access.json").string();
  AccessList list;
  try {
    const auto j = nlohmann::json::parse(read_file(path));
    list.robots = j.at("robots").get<std::vector<std::string>>();
    list.admins = j.at("admins").get<std::vector<std::string>>();
  } catch (const nlohmann::json::exception& e) {
    fail(path, std::string("is not {\"robots\": [...], \"admins\": [...]} JSON (") + e.what() + ")");
  }
  for (const auto* names : {&list.robots, &list.admins})
    for (const auto& n : *names)
      if (!valid_identity_name(n)) fail(path, "identity '" + n + "' is not [A-Za-z][A-Za-z0-9_-]{0,62}");
  if (list.robots.empty() && list.admins.empty()) fail(path, "lists no client identity");
  return list;
}

std::string request_topic(const std::string& identity) {
  return identity.empty() ? kRequestTopic : std::string(kRequestTopic) + "/" + identity;
}
std::string frames_topic(const std::string& identity) {
  return identity.empty() ? kFramesTopic : std::string(kFramesTopic) + "/" + identity;
}
std::string reply_topic(const std::string& identity) {
  return identity.empty() ? kReplyTopic : std::string(kReplyTopic) + "/" + identity;
}

}  // namespace insightmap::protocol
