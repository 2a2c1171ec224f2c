// The c10d calls the `dist` crate makes, as a C API: a TCPStore (server on rank 0 or a
// client of a launcher's store, optionally under a prefix), a ProcessGroupGloo on it with
// a timeout, and all-reduce (sum), broadcast and barrier on single CPU tensors. Tensors
// are tch's handles (`at::Tensor*`). Every C++ exception becomes an error string the
// caller frees with `hamer_dist_free_error`. A differentiable all-reduce (an autograd
// function whose backward all-reduces the gradient) serves synchronised BatchNorm.
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <torch/csrc/autograd/custom_function.h>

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

namespace {

void allreduce_in_place(hamer_dist_group* g, at::Tensor& t) {
  std::vector<at::Tensor> v{t};
  g->pg->allreduce(v)->wait();
}

// The sum over the group as an autograd function: forward all-reduces the input, backward
// all-reduces the incoming gradient (d(sum_q x_q)/d x_r = 1 for every rank's loss), so a
// statistic summed over the ranks (synchronised BatchNorm) gets the whole batch's gradient.
// The group's pointer travels as an integer in the saved data.
struct AllReduceSum : public torch::autograd::Function<AllReduceSum> {
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& x, int64_t group) {
    ctx->saved_data["group"] = group;
    at::Tensor y = x.detach().contiguous().clone();
    allreduce_in_place(reinterpret_cast<hamer_dist_group*>(group), y);
    return y;
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx, torch::autograd::variable_list grads) {
    auto* g = reinterpret_cast<hamer_dist_group*>(ctx->saved_data["group"].toInt());
    at::Tensor gy = grads[0].contiguous().clone();
    allreduce_in_place(g, gy);
    return {gy, at::Tensor()};
  }
};

}  // namespace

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
    allreduce_in_place(g, *t);
  });
}

at::Tensor* hamer_dist_allreduce_sum_autograd(hamer_dist_group* g, at::Tensor* t, char** err) {
  at::Tensor* out = nullptr;
  guarded(err, [&] { out = new at::Tensor(AllReduceSum::apply(*t, reinterpret_cast<int64_t>(g))); });
  return out;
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
