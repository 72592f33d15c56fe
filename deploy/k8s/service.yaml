# Headless: every replica has its own DNS record (omnid-N... via the pods' addresses), which is
# what HAProxy (deploy/haproxy/, `server-template` with DNS) needs to hash robots onto replicas.
# A ClusterIP Service would balance per connection and move a robot's StreamPredict session.
apiVersion: v1
kind: Service
metadata:
  name: omnid
  labels: {app.kubernetes.io/name: omnid}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: omnid}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
    - {name: agent, port: 50052, targetPort: agent}
    - {name: metrics, port: 9464, targetPort: metrics}
