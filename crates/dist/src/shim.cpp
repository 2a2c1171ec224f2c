// The c10d calls the `dist` crate makes, as a C API: a TCPStore (server on rank 0 or a
// client of a launcher's store, optionally under a prefix), a ProcessGroupGloo on it with
// a timeout, and all-reduce (sum), broadcast and barrier on single CPU tensors. Tensors
// are tch's handles (`at::Tensor*`). Every C++ exception becomes an error string the
// caller frees with `hamer_dist_free_error`.
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace {

char* copy_message(const char* what) {
  size_t n = std::strlen(what);
  char* out = static_cast<char*>(std::malloc(n + 1));
  if (out != nullptr) {
    std::memcpy(out, what, n + 1);
  }
  return out;
}

template <typename F>
int guarded(char** err, F&& body) {
  *err = nullptr;
  try {
    body();
    return 0;
  } catch (const std::exception& e) {
    *err = copy_message(e.what());
  } catch (...) {
    *err = copy_message("unknown C++ exception");
  }
  return 1;
}

}  // namespace

struct hamer_dist_group {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> pg;
};

extern "C" {

void hamer_dist_free_error(char* err) { std::free(err); }

hamer_dist_group* hamer_dist_gloo_new(const char* host, uint16_t port, int is_server, int rank, int world,
                                      int64_t timeout_ms, const char* prefix, const char* interface_name,
                                      char** err) {
  hamer_dist_group* out = nullptr;
  guarded(err, [&] {
    c10d::TCPStoreOptions o;
    o.port = port;
    o.isServer = is_server != 0;
    if (o.isServer) {
      o.numWorkers = static_cast<size_t>(world);
    }
    o.waitWorkers = false;
    o.timeout = std::chrono::milliseconds(timeout_ms);
    c10::intrusive_ptr<c10d::Store> store = c10::make_intrusive<c10d::TCPStore>(std::string(host), o);
    if (prefix != nullptr && *prefix != '\0') {
      store = c10::make_intrusive<c10d::PrefixStore>(std::string(prefix), store);
    }
    auto opts = c10d::ProcessGroupGloo::Options::create(std::chrono::milliseconds(timeout_ms));
    if (interface_name != nullptr && *interface_name != '\0') {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(std::string(interface_name)));
    } else {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    auto pg = c10::make_intrusive<c10d::ProcessGroupGloo>(store, rank, world, opts);
    out = new hamer_dist_group{store, pg};
  });
  return out;
}

void hamer_dist_group_free(hamer_dist_group* g) { delete g; }

int hamer_dist_allreduce_sum(hamer_dist_group* g, at::Tensor* t, char** err) {
  return guarded(err, [&] {
    std::vector<at::Tensor> v{*t};
    g->pg->allreduce(v)->wait();
  });
}

int hamer_dist_broadcast(hamer_dist_group* g, at::Tensor* t, int root, char** err) {
  return guarded(err, [&] {
    std::vector<at::Tensor> v{*t};
    c10d::BroadcastOptions o;
    o.rootRank = root;
    g->pg->broadcast(v, o)->wait();
  });
}

int hamer_dist_barrier(hamer_dist_group* g, char** err) {
  return guarded(err, [&] { g->pg->barrier()->wait(); });
}

}  // extern "C"
