// `mtc keygen --out BASE`: a CURVE key pair for a client, member or server.
#include <iostream>

#include "client/commands.h"

namespace mtc::cli {

// `mtc keygen --out BASE`: a fresh CURVE key pair in BASE.key (0600) and
// BASE.pub; the public key on stdout.
int Keygen(int argc, char** argv) {
  mtc::Flags f("mtc", "mtc keygen --out BASE [--force]",
               "Writes a CURVE key pair: BASE.key (the secret, mode 0600: give it to the process "
               "with --curve-secret) and BASE.pub (the public key and name: append it to the "
               "server's allow-list, or pass it as --curve-server-key). Prints the public key.");
  f.Add("out", "", "path of the key pair without extension, e.g. keys/alice").Required();
  f.AddBool("force", false, "replace existing files");
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  auto keys = mtc::transport::GenerateCurveKeyPair();
  if (!keys.ok()) return ExitFor(keys.status());
  if (auto st = mtc::transport::WriteKeyFiles(f.Get("out"), *keys, f.GetBool("force")); !st.ok()) {
    std::cerr << "mtc keygen: " << st.ToString() << "\n";
    return kExitRefused;
  }
  std::cout << keys->public_key << "\n";
  return 0;
}

}  // namespace mtc::cli
