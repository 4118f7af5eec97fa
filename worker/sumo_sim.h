// The Simulator over libsumo. libsumo is process-global: at most one
// LibsumoSimulator may be loaded per process at a time (checked). This is the
// only file pair in mtc that includes libsumo headers.
#pragma once

#include <string>
#include <vector>

#include "worker/simulator.h"

namespace mtc::worker {

class LibsumoSimulator final : public Simulator {
 public:
  LibsumoSimulator() = default;
  ~LibsumoSimulator() override;
  LibsumoSimulator(const LibsumoSimulator&) = delete;
  LibsumoSimulator& operator=(const LibsumoSimulator&) = delete;

  Status Start(const SimLaunch& launch) override;
  void Close() override;
  bool loaded() const override { return loaded_; }
  Status Step(StepEvents* events) override;
  double time_s() const override { return time_s_; }
  Status GetVehicles(std::vector<VehicleState>* out) override;
  void SetReadLanes(bool on) override { read_lanes_ = on; }
  Status VehicleLane(const std::string& veh, std::string* lane, double* pos) override;
  StatusOr<std::vector<std::string>> Route(const std::string& veh) override;
  int PendingCount() override;
  Status DefineVehicleType(const std::string& id) override;
  Status SetVehicleType(const std::string& veh, const std::string& type) override;
  Status SetSpeedMode(const std::string& veh, int mode) override;
  StatusOr<double> AllowedSpeed(const std::string& veh) override;
  Status SetSpeed(const std::string& veh, double speed) override;
  Status HoldLightsGreen() override;

  // The sumo command line of the last Start (argv[0] = "sumo").
  const std::vector<std::string>& command() const { return command_; }
  // The command line for the same launch, for the `sumo` binary.
  static std::vector<std::string> CommandLine(const SimLaunch& launch);

  // Check the vehicle list GetVehicles keeps (see below) against SUMO's
  // getIDList in every GetVehicles; a difference is an Internal error naming
  // it. For tests; off by default. MTC_VERIFY_VEHICLE_LIST=1 turns it on too.
  void set_verify_vehicle_list(bool on) { verify_ = on; }
  // Times the kept list was rebuilt from getIDList because a getter did not
  // know one of its vehicles (0 unless SUMO removed one without reporting it).
  int vehicle_list_resyncs() const { return resyncs_; }

 private:
  Status Resync();

  bool loaded_ = false;
  double time_s_ = 0;
  std::vector<std::string> command_;
  // The vehicles in the network, kept from the step events instead of asking
  // getIDList (which walks every loaded vehicle, inserted or not: half the
  // state fetch in dense scenarios): departed in, arrived (incl. removed)
  // out, sorted as getIDList returns them (by id); teleporting ones (between
  // a starting and an ending teleport) are in `jumping_`, not visible.
  std::vector<std::string> present_;
  std::vector<std::string> jumping_;  // sorted
  bool verify_ = false;
  bool read_lanes_ = false;
  int resyncs_ = 0;
};

}  // namespace mtc::worker
