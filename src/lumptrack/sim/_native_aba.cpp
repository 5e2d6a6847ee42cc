// Pinocchio's articulated-body algorithm behind a C interface, for lumptrack's compiled
// closed loop (lumptrack/sim/_native.py builds this file against the installed Pinocchio).
//
// A handle owns a copy of a model (read from Pinocchio's own serialization, so it is the
// caller's model to the bit) and its data. The loop calls lt_aba between its compiled
// stages instead of going back to Python for pin.aba.
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>

#include <memory>
#include <string>

namespace {

struct Handle {
  pinocchio::Model model;
  std::unique_ptr<pinocchio::Data> data;
};

}  // namespace

extern "C" {

// The model serialized by pin.Model.saveToString(); nullptr if it cannot be read.
void* lt_open(const char* text, long size) noexcept {
  try {
    std::unique_ptr<Handle> handle(new Handle);
    handle->model.loadFromString(std::string(text, static_cast<std::size_t>(size)));
    handle->data.reset(new pinocchio::Data(handle->model));
    return handle.release();
  } catch (...) {
    return nullptr;
  }
}

void lt_close(void* handle) noexcept { delete static_cast<Handle*>(handle); }

long lt_nq(void* handle) noexcept { return static_cast<Handle*>(handle)->model.nq; }

long lt_nv(void* handle) noexcept { return static_cast<Handle*>(handle)->model.nv; }

// ddq = aba(q, v, tau) in the world convention (lumptrack.sim.plant.ABA_CONVENTION).
// Returns 0, or 1 if Pinocchio raised (the loop then stops).
int lt_aba(void* handle, const double* q, const double* v, const double* tau,
           double* ddq) noexcept {
  try {
    Handle* h = static_cast<Handle*>(handle);
    const Eigen::Index nq = h->model.nq, nv = h->model.nv;
    Eigen::Map<const Eigen::VectorXd> Q(q, nq), V(v, nv), T(tau, nv);
    pinocchio::aba(h->model, *h->data, Q, V, T, pinocchio::Convention::WORLD);
    Eigen::Map<Eigen::VectorXd>(ddq, nv) = h->data->ddq;
    return 0;
  } catch (...) {
    return 1;
  }
}

}  // extern "C"
